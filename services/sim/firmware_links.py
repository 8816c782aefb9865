"""The socket ends of firmware-in-the-loop, and the loop that serves them in real time.

- ``JsonUdpServer(port)``: ArduPilot SITL's JSON physics port. Bound to host:port, it
  answers every datagram to the address it came from (SIM_JSON sends from an ephemeral
  port, so the reply address is learnt, never configured).
- ``HilTcpServer(port)``: PX4's simulator MAVLink port (simulator_mavlink connects as a
  TCP client to 4560 + instance). One firmware at a time; a new connection replaces the old.

``serve(server, handler, stop, on_frame)`` is the real-time loop: it waits for the firmware
(select, 0.1 s so a stop is seen), passes its bytes to ``handler`` (the pure lockstep
core, which returns what to send back) and calls ``on_frame`` after each answer (the node
publishes there). The firmware paces the world: nothing moves while it sends nothing. A
handler that raises is counted in ``server.errors`` and logged; the loop goes on.
"""
from __future__ import annotations

import logging
import select
import socket
import threading
from collections.abc import Callable

from services.runtime.ratelog import RateLimitedLog
from services.sim.mavlink_links import recv_ready

log = logging.getLogger(__name__)
_rlog = RateLimitedLog(log, 2.0)
MAX_DATAGRAM = 65535


class JsonUdpServer:
    """UDP socket of the JSON interface (see module doc)."""

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.errors = 0
        self.firmware_address: tuple[str, int] | None = None

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def exchange(self, handler: Callable[[bytes], bytes | None], on_frame: Callable[[], None]) -> None:
        """Answer every datagram waiting now."""
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:   # ICMP unreachable of an earlier answer (firmware gone)
                _rlog.warning("recv", "JSON port: %s", e)
                return
            if addr != self.firmware_address:
                log.info("ArduPilot JSON frames from %s:%d", *addr)
                self.firmware_address = addr
            reply = handler(data)
            if reply is not None:
                self.sock.sendto(reply, addr)
                on_frame()

    def close(self) -> None:
        self.sock.close()


class HilTcpServer:
    """Listening TCP socket of PX4's simulator interface and the one firmware connected."""

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((host, port))
        self.server.listen(1)
        self.server.setblocking(False)
        self.conn: socket.socket | None = None
        self.errors = 0
        self.connections = 0

    @property
    def local_address(self) -> tuple[str, int]:
        return self.server.getsockname()

    def fileno(self) -> int:
        return self.conn.fileno() if self.conn is not None else self.server.fileno()

    def filenos(self) -> list[int]:
        return [self.server.fileno()] + ([self.conn.fileno()] if self.conn is not None else [])

    def _accept(self) -> bool:
        try:
            conn, addr = self.server.accept()
        except (BlockingIOError, InterruptedError):
            return False
        if self.conn is not None:
            self.conn.close()
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn = conn
        self.connections += 1
        log.info("PX4 simulator link from %s:%d (connection %d)", *addr, self.connections)
        return True

    def exchange(self, handler: Callable[[bytes], bytes | None], on_frame: Callable[[], None]) -> None:
        """Accept a (re)connecting firmware, then handle every byte waiting now. The
        handler is called with b"" once per new connection (a firmware (re)start)."""
        if self._accept():
            self._send(handler(b""))
        conn = self.conn
        while conn is not None and (data := recv_ready(conn)) is not None:
            if not data:
                log.info("PX4 simulator link closed")
                conn.close()
                self.conn = None
                return
            reply = handler(data)
            if reply:
                self._send(reply)
                on_frame()

    def _send(self, data: bytes | None) -> None:
        if not data or self.conn is None:
            return
        try:
            self.conn.setblocking(True)
            self.conn.sendall(data)
        except OSError as e:
            _rlog.warning("send", "PX4 simulator link: %s", e)
        finally:
            if self.conn is not None:
                self.conn.setblocking(False)

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.server.close()


def serve(server, handler: Callable[[bytes], bytes | None], stop: threading.Event,
          on_frame: Callable[[], None], wait_s: float = 0.1) -> None:
    """The real-time loop (module doc) until ``stop`` is set."""
    while not stop.is_set():
        fds = server.filenos() if hasattr(server, "filenos") else [server.fileno()]
        ready, _, _ = select.select(fds, [], [], wait_s)
        if not ready:
            continue
        try:
            server.exchange(handler, on_frame)
        except Exception as e:  # the physics thread outlives any one failure; counted
            server.errors += 1
            _rlog.error("frame", "firmware frame failed (%d so far): %r", server.errors, e)
