"""Byte transports of the sim's MAVLink endpoint: UDP the way PX4 SITL does it, TCP the
way ArduPilot SITL does it, and the autopilot side of an in-process pipe for lockstep
stacks. No MAVLink here: each peer's bytes go to its own parser.

- ``UdpLink(local_port, remote)``: bound to 127.0.0.1:local_port (0 = ephemeral); sends to
  ``remote`` (PX4 SITL: from 18570 to the GCS on 14550, from 14580 to the offboard API on
  14540) until the first valid (with signing: validly signed) MAVLink message arrives, then
  answers that sender only and drops every other address (PX4's mavlink module on UDP locks
  to its first client; junk or a second sender does not steal the link). Bound without
  SO_REUSEADDR, so no other process can bind the same port and take the datagrams.
- ``TcpServerLink(port)``: listens on host:port (ArduPilot SITL: 5760) and serves every
  connected client; a client that hangs up or errors is dropped.

- ``InprocLink(name)``: the "autopilot" end of services/runtime/mavlink_pipe.py's pipe
  ``inproc:<name>`` (the bridge holds the "companion" end); one peer, always connected.
  Bytes are kept for ``receive()`` unless ``set_receiver(push)`` hands them on as they
  arrive (the lockstep node gives it a Node.input_queue push). No thread, no socket.

All sockets are non-blocking; ``fileno()``s are given to the runner's selector.
"""
from __future__ import annotations

import collections
import logging
import socket
from collections.abc import Callable
from typing import Any

from services.runtime import mavlink_pipe

log = logging.getLogger(__name__)

MAX_DATAGRAM = 65535


def recv_ready(conn: socket.socket) -> bytes | None:
    """What a non-blocking stream socket holds now: bytes, b"" when the other end is gone
    (hung up or errored), None when nothing is waiting."""
    try:
        return conn.recv(MAX_DATAGRAM)
    except (BlockingIOError, InterruptedError):
        return None
    except OSError:
        return b""


class Peer:
    """One remote end: its address and its own parser state (set by the endpoint)."""

    def __init__(self, address: Any) -> None:
        self.address = address
        self.parser: Any = None   # the endpoint's pymavlink parser of this peer
        self.state: Any = None    # the endpoint's stream schedule of this peer


class UdpLink:
    """One UDP socket; exactly one peer (the configured or the last-heard remote)."""

    kind = "udp"

    def __init__(self, local_port: int = 0, remote: tuple[str, int] | None = None,
                 host: str = "127.0.0.1") -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, local_port))
        self.sock.setblocking(False)
        self.peer = Peer(remote)
        self.locked = False
        self.errors = 0

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def peers(self) -> list[Peer]:
        return [self.peer] if self.peer.address is not None else []

    def receive(self) -> list[tuple[Peer, bytes, tuple]]:
        out: list[tuple[Peer, bytes, tuple]] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError as e:  # e.g. ICMP port unreachable surfacing as ECONNREFUSED
                self.errors += 1
                log.debug("udp receive error: %s", e)
                return out
            out.append((self.peer, data, addr))

    def accepts(self, peer: Peer, addr) -> bool:
        """Whether a datagram from addr is for the endpoint: anyone before the lock, then the peer."""
        return not self.locked or addr == peer.address

    def adopt(self, peer: Peer, addr) -> None:
        """Lock to addr if not locked yet (it sent a valid MAVLink message) and answer it only."""
        if not self.locked:
            peer.address, self.locked = addr, True

    def send(self, peer: Peer, data: bytes) -> None:
        try:
            self.sock.sendto(data, peer.address)
        except OSError:  # nobody listening yet, buffer full: a datagram is lost, as on a radio
            self.errors += 1

    def close(self) -> None:
        self.sock.close()


class TcpServerLink:
    """A listening TCP socket and its connected clients (one Peer each)."""

    kind = "tcp"

    def __init__(self, port: int = 0, host: str = "127.0.0.1") -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((host, port))
        self.server.listen(4)
        self.server.setblocking(False)
        self.clients: dict[socket.socket, Peer] = {}
        self.errors = 0

    @property
    def local_address(self) -> tuple[str, int]:
        return self.server.getsockname()

    def fileno(self) -> int:
        return self.server.fileno()

    def filenos(self) -> list[int]:
        return [self.server.fileno(), *(c.fileno() for c in self.clients)]

    def peers(self) -> list[Peer]:
        return list(self.clients.values())

    def _accept(self) -> None:
        while True:
            try:
                conn, addr = self.server.accept()
            except (BlockingIOError, InterruptedError):
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.clients[conn] = Peer(addr)
            log.info("tcp client %s:%d connected", *addr)

    def receive(self) -> list[tuple[Peer, bytes, tuple]]:
        self._accept()
        out = []
        for conn, peer in list(self.clients.items()):
            while (data := recv_ready(conn)) is not None:
                if not data:
                    self._drop(conn)
                    break
                out.append((peer, data, peer.address))
        return out

    def _drop(self, conn: socket.socket) -> None:
        peer = self.clients.pop(conn, None)
        conn.close()
        if peer is not None:
            log.info("tcp client %s:%d left", *peer.address)

    def accepts(self, peer: Peer, addr) -> bool:
        """A TCP peer is its connection: everything on it is its own."""
        return True

    def adopt(self, peer: Peer, addr) -> None:
        """TCP peers are their connection; nothing to learn."""

    def send(self, peer: Peer, data: bytes) -> None:
        for conn, p in list(self.clients.items()):
            if p is peer:
                try:
                    conn.sendall(data)
                except BlockingIOError:  # client not reading: this message is lost
                    self.errors += 1
                except OSError:
                    self.errors += 1
                    self._drop(conn)

    def close(self) -> None:
        for conn in list(self.clients):
            conn.close()
        self.clients.clear()
        self.server.close()


class InprocLink:
    """The autopilot end of an in-process MAVLink pipe (see the module doc)."""

    kind = "inproc"

    def __init__(self, name: str) -> None:
        self.name = name
        self.end = mavlink_pipe.endpoint(name, "autopilot")
        self.peer = Peer(f"inproc:{name}")
        self._inbox: collections.deque[bytes] = collections.deque()
        self.end.set_receiver(self._inbox.append)
        self.errors = 0

    def set_receiver(self, push: Callable[[bytes], None]) -> None:
        """Hand incoming bytes to ``push`` as they arrive instead of keeping them for receive()."""
        while self._inbox:
            push(self._inbox.popleft())
        self.end.set_receiver(push)

    def fileno(self) -> int:
        raise OSError("an in-process MAVLink link has no file descriptor")

    def filenos(self) -> list[int]:
        return []

    def peers(self) -> list[Peer]:
        return [self.peer]

    def receive(self) -> list[tuple[Peer, bytes, None]]:
        out = [(self.peer, data, None) for data in self._inbox]
        self._inbox.clear()
        return out

    def accepts(self, peer: Peer, addr) -> bool:
        """The pipe has one fixed peer."""
        return True

    def adopt(self, peer: Peer, addr) -> None:
        """The pipe has one fixed peer; nothing to learn."""

    def send(self, peer: Peer, data: bytes) -> None:
        self.end.send(data)

    def close(self) -> None:
        self.end.close()
