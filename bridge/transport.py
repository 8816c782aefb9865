"""Byte transports of the MAVLink links (adapter): UDP listen (``udpin``), UDP send-to
(``udpout``), TCP client (``tcp``), TCP server (``tcpin``) and a serial tty (``DEVICE:BAUD``).

Two rules hold for every transport (issue 10, "MAVLink hygiene"):

- **A write never blocks.** Sockets and the tty are non-blocking; a stream (TCP, serial)
  keeps a bounded output buffer flushed by the receive loop, and a message that does not fit
  is dropped whole (counted in ``tx_dropped``), never half-written. A TCP client reconnects
  from the receive loop, with a back-off; while it is down a write returns False at once.
- **Replies go to one peer.** ``udpin`` sends nothing until ``set_peer`` names a peer (the
  link does so on the autopilot's HEARTBEAT) and, once ``lock``ed, drops datagrams from every
  other address (counted in ``foreign``). ``udpout`` is a connected socket: the kernel drops
  datagrams from other addresses. ``tcpin`` serves its first client and refuses the others.

Ports are bound without SO_REUSEADDR, so no other process can bind the same port and take
the datagrams. ``read(timeout_s)`` (the receive thread's loop) returns ``[(bytes, addr)]``.
"""
from __future__ import annotations

import errno
import logging
import os
import re
import select
import socket
import termios
import threading
import time
from typing import Any

from services.runtime.ratelog import RateLimitedLog

log = logging.getLogger(__name__)
_rlog = RateLimitedLog(log, 5.0)

Addr = Any  # (host, port) of a socket peer, or the device path of a tty
#: bound of a stream's output buffer [bytes] (about 0.5 s of a 921600-baud serial link)
TX_BUFFER_BYTES = 64 * 1024
#: wait before a TCP client or a tty tries to (re)open [s]
REOPEN_BACKOFF_S = 0.5
#: largest datagram or chunk read at once [bytes]
READ_BYTES = 65536


class TransportError(RuntimeError):
    """A transport that cannot be opened (bad URL, address in use, device missing)."""


def _host_port(rest: str, url: str) -> tuple[str, int]:
    m = re.fullmatch(r"(.*):(\d+)", rest)
    if not m:
        raise TransportError(f"MAVLink URL {url!r}: expected HOST:PORT")
    return m.group(1) or "0.0.0.0", int(m.group(2))


class Transport:
    """Base: counters and the one-peer rule. Subclasses implement read/write/fileno."""

    kind = ""

    def __init__(self) -> None:
        self.peer: Addr | None = None
        self.locked = False
        self.foreign = self.tx_dropped = self.unaddressed = self.connects = 0

    def set_peer(self, addr: Addr) -> None:
        """Where replies go until locked (and after)."""
        if not self.locked:
            self.peer = addr

    def lock(self, addr: Addr) -> None:
        """Only ``addr`` is heard and answered from now on."""
        self.peer, self.locked = addr, True

    def unlock(self) -> None:
        """Forget the peer (the link calls this when the locked peer went silent)."""
        self.locked = False

    @property
    def connected(self) -> bool:
        return True

    def read(self, timeout_s: float) -> list[tuple[bytes, Addr]]:
        raise NotImplementedError

    def write(self, data: bytes) -> bool:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class UdpTransport(Transport):
    """``udpin:HOST:PORT`` (bound; answers the peer set by the link) or ``udpout:HOST:PORT``
    (connected to that address: it is the peer from the start)."""

    def __init__(self, url: str) -> None:
        super().__init__()
        self.kind, rest = url.split(":", 1)
        host, port = _host_port(rest, url)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if self.kind == "udpin":
                self.sock.bind((host, port))
            else:
                self.sock.connect((host, port))
                self.lock((host, port))
        except OSError as e:
            self.sock.close()
            raise TransportError(f"cannot open MAVLink {url!r}: {e}") from None
        self.sock.setblocking(False)
        self.connects = 1

    def read(self, timeout_s: float) -> list[tuple[bytes, Addr]]:
        if not select.select([self.sock], [], [], timeout_s)[0]:
            return []
        out: list[tuple[bytes, Addr]] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(READ_BYTES)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:   # udpout: nobody listens there (yet)
                return out
            if self.locked and addr != self.peer:
                self.foreign += 1
                continue
            out.append((data, addr))

    def write(self, data: bytes) -> bool:
        if self.peer is None:
            self.unaddressed += 1
            return False
        try:
            if self.kind == "udpout":
                self.sock.send(data)
            else:
                self.sock.sendto(data, self.peer)
            return True
        except (BlockingIOError, InterruptedError):
            self.tx_dropped += 1
        except OSError as e:                 # ECONNREFUSED, no route: the datagram is lost
            self.tx_dropped += 1
            _rlog.warning("udp-tx", "MAVLink datagram to %s lost: %r", self.peer, e)
        return False

    def close(self) -> None:
        self.sock.close()


class _StreamTransport(Transport):
    """A byte stream (TCP, tty): bounded output buffer, reopened from the read loop."""

    def __init__(self, url: str) -> None:
        super().__init__()
        self.url = url
        self._fd: Any = None                 # socket or os fd, None while down
        self._out = bytearray()
        self._lock = threading.Lock()
        self._next_open = 0.0

    # subclass hooks
    def _open(self) -> Any:
        raise NotImplementedError

    def _recv(self, fd: Any) -> bytes:
        raise NotImplementedError

    def _send(self, fd: Any, data: bytes) -> int:
        raise NotImplementedError

    def _close_fd(self, fd: Any) -> None:
        raise NotImplementedError

    @property
    def connected(self) -> bool:
        return self._fd is not None

    def _ensure_open(self) -> bool:
        if self._fd is not None:
            return True
        if time.monotonic() < self._next_open:
            return False
        self._next_open = time.monotonic() + REOPEN_BACKOFF_S
        try:
            fd = self._open()
        except OSError as e:
            _rlog.warning("open", "MAVLink %s not open: %r (retrying)", self.url, e)
            return False
        if fd is None:
            return False
        with self._lock:
            self._fd, self._out = fd, bytearray()
        self.connects += 1
        log.info("MAVLink %s open (connection %d)", self.url, self.connects)
        return True

    def _drop(self, why: Any) -> None:
        with self._lock:
            fd, self._fd = self._fd, None
        if fd is not None:
            _rlog.warning("down", "MAVLink %s closed: %r", self.url, why)
            self._close_fd(fd)

    def read(self, timeout_s: float) -> list[tuple[bytes, Addr]]:
        if not self._ensure_open():
            time.sleep(min(timeout_s, REOPEN_BACKOFF_S))
            return []
        fd = self._fd
        wants_write = bool(self._out)
        try:
            r, w, _ = select.select([fd], [fd] if wants_write else [], [], timeout_s)
        except (OSError, ValueError) as e:
            self._drop(e)
            return []
        if w:
            self._flush()
        if not r:
            return []
        try:
            data = self._recv(fd)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError as e:
            self._drop(e)
            return []
        if not data:
            self._drop("end of stream")
            return []
        return [(data, self.peer)]

    def write(self, data: bytes) -> bool:
        with self._lock:
            if self._fd is None:
                self.tx_dropped += 1
                return False
            if len(self._out) + len(data) > TX_BUFFER_BYTES:
                self.tx_dropped += 1
                return False
            self._out += data
        self._flush()
        return True

    def _flush(self) -> None:
        with self._lock:
            if self._fd is None or not self._out:
                return
            try:
                n = self._send(self._fd, bytes(self._out))
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:
                err: Any = e
            else:
                del self._out[:n]
                return
        self._drop(err)

    def close(self) -> None:
        self._drop("closed")


class TcpClient(_StreamTransport):
    """``tcp:HOST:PORT`` (ArduPilot SITL serves 5760): connects, reconnects when it drops."""

    kind = "tcp"

    def __init__(self, url: str) -> None:
        super().__init__(url)
        self.addr = _host_port(url.split(":", 1)[1], url)
        self.lock(self.addr)

    def _open(self) -> Any:
        s = socket.create_connection(self.addr, timeout=REOPEN_BACKOFF_S)
        s.setblocking(False)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return s

    def _recv(self, fd: Any) -> bytes:
        return bytes(fd.recv(READ_BYTES))

    def _send(self, fd: Any, data: bytes) -> int:
        return int(fd.send(data))

    def _close_fd(self, fd: Any) -> None:
        fd.close()


class TcpServer(TcpClient):
    """``tcpin:HOST:PORT``: serves its first client; later ones are refused while it stays."""

    kind = "tcpin"

    def __init__(self, url: str) -> None:
        _StreamTransport.__init__(self, url)
        addr = _host_port(url.split(":", 1)[1], url)
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            self.listener.bind(addr)
            self.listener.listen(1)
        except OSError as e:
            self.listener.close()
            raise TransportError(f"cannot open MAVLink {url!r}: {e}") from None
        self.listener.setblocking(False)

    def _open(self) -> Any:
        self._next_open = 0.0                # accepting is cheap: no back-off
        if not select.select([self.listener], [], [], 0.02)[0]:
            return None
        s, addr = self.listener.accept()
        s.setblocking(False)
        self.peer = addr
        return s

    def read(self, timeout_s: float) -> list[tuple[bytes, Addr]]:
        if self._fd is not None:             # refuse a second client
            try:
                extra, _ = self.listener.accept()
                extra.close()
                self.foreign += 1
            except (BlockingIOError, InterruptedError):
                pass
        return super().read(timeout_s)

    def close(self) -> None:
        super().close()
        self.listener.close()


def _baud_constant(baud: int) -> int:
    name = f"B{baud}"
    if not hasattr(termios, name):
        raise TransportError(f"serial baud {baud} not supported by this OS")
    return int(getattr(termios, name))


class SerialTransport(_StreamTransport):
    """``DEVICE:BAUD``: a tty opened raw and non-blocking (termios), reopened if it goes away."""

    kind = "serial"

    def __init__(self, device: str, baud: int) -> None:
        super().__init__(f"{device}:{baud}")
        self.device, self.speed = device, _baud_constant(baud)
        self.lock(device)
        if not os.path.exists(device):
            raise TransportError(f"cannot open MAVLink {self.url!r}: no such device")

    def _open(self) -> Any:
        fd = os.open(self.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            attrs = termios.tcgetattr(fd)
            attrs[0] = 0                                  # iflag: raw
            attrs[1] = 0                                  # oflag: raw
            attrs[2] = termios.CS8 | termios.CREAD | termios.CLOCAL
            attrs[3] = 0                                  # lflag: no echo, no canonical mode
            attrs[4] = attrs[5] = self.speed
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except termios.error as e:
            os.close(fd)
            raise OSError(errno.ENOTTY, f"not a tty: {e}") from None
        return fd

    def _recv(self, fd: Any) -> bytes:
        return os.read(fd, READ_BYTES)

    def _send(self, fd: Any, data: bytes) -> int:
        return os.write(fd, data)

    def _close_fd(self, fd: Any) -> None:
        os.close(fd)


def open_transport(url: str) -> Transport:
    """The transport of a URL (see the module doc); TransportError if it cannot be opened."""
    if url.startswith(("udpin:", "udpout:")):
        return UdpTransport(url)
    if url.startswith("udp:"):
        return UdpTransport("udpin:" + url[4:])     # pymavlink's "udp:" listens
    if url.startswith("tcp:"):
        return TcpClient(url)
    if url.startswith("tcpin:"):
        return TcpServer(url)
    m = re.fullmatch(r"(/[^:,]+)(?:[:,](\d+))?", url)
    if m:
        return SerialTransport(m.group(1), int(m.group(2) or 57600))
    raise TransportError(f"cannot parse MAVLink URL {url!r} (udpin:, udpout:, tcp:, tcpin:, /dev/DEVICE:BAUD)")
