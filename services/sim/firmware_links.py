"""The socket ends of firmware-in-the-loop, and the loop that serves them in real time.

- ``JsonUdpServer(port)``: ArduPilot SITL's JSON physics port. Bound to host:port, it
  answers every datagram to the address it came from (SIM_JSON sends from an ephemeral
  port, so the reply address is learnt, never configured).
- ``HilTcpServer(port)``: PX4's simulator MAVLink port (simulator_mavlink connects as a
  TCP client to 4560 + instance). One firmware at a time; a new connection replaces the old.

``serve(server, core, stop, on_frame)`` is the real-time loop. The lockstep core (pure,
ardupilot_lockstep.JsonLockstep or px4_lockstep.HilLockstep) answers the firmware's bytes
(``on_input``), a new connection (``on_connect``) and, when it paces the world itself,
its own wake-ups (``wake_in_s`` / ``on_idle``); the loop sends what it returns and calls
``on_frame`` after each (the node publishes there). It waits in select() at most 0.1 s so
a stop is seen. A core call that raises is counted in ``server.errors`` and logged; the
loop goes on.
"""
from __future__ import annotations

import logging
import select
import socket
import threading
import time
from collections.abc import Callable
from typing import Protocol

from services.runtime.ratelog import RateLimitedLog
from services.sim.mavlink_links import recv_ready

log = logging.getLogger(__name__)
_rlog = RateLimitedLog(log, 2.0)
MAX_DATAGRAM = 65535
MAX_WAIT_S = 0.1


class LockstepCore(Protocol):
    def on_input(self, data: bytes) -> bytes | None: ...
    def on_connect(self) -> bytes | None: ...
    def on_disconnect(self) -> None: ...
    def on_idle(self, now_s: float) -> bytes | None: ...
    def wake_in_s(self, now_s: float) -> float | None: ...
    def counters(self) -> str: ...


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

    def filenos(self) -> list[int]:
        return [self.sock.fileno()]

    def exchange(self, core: LockstepCore, on_frame: Callable[[], None]) -> None:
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
            self.send(core.on_input(data), on_frame)

    def send(self, data: bytes | None, on_frame: Callable[[], None]) -> None:
        if data and self.firmware_address is not None:
            self.sock.sendto(data, self.firmware_address)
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

    def filenos(self) -> list[int]:
        return [self.server.fileno()] + ([self.conn.fileno()] if self.conn is not None else [])

    def _accept(self) -> bool:
        try:
            conn, addr = self.server.accept()
        except (BlockingIOError, InterruptedError):
            return False
        if self.conn is not None:
            self.conn.close()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        self.conn = conn
        self.connections += 1
        log.info("PX4 simulator link from %s:%d (connection %d)", *addr, self.connections)
        return True

    def exchange(self, core: LockstepCore, on_frame: Callable[[], None]) -> None:
        """Accept a (re)connecting firmware, then hand every byte waiting now to the core."""
        if self._accept():
            self.send(core.on_connect(), on_frame)
        while self.conn is not None and (data := recv_ready(self.conn)) is not None:
            if not data:
                log.info("PX4 simulator link closed")
                self.conn.close()
                self.conn = None
                core.on_disconnect()
                return
            self.send(core.on_input(data), on_frame)

    def send(self, data: bytes | None, on_frame: Callable[[], None]) -> None:
        if not data or self.conn is None:
            return
        try:
            self.conn.setblocking(True)
            self.conn.sendall(data)
        except OSError as e:
            _rlog.warning("send", "PX4 simulator link: %s", e)
            return
        finally:
            if self.conn is not None:
                self.conn.setblocking(False)
        on_frame()

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.server.close()


def serve(server, core: LockstepCore, stop: threading.Event, on_frame: Callable[[], None],
          wall_s: Callable[[], float] = time.monotonic) -> None:
    """The real-time loop (module doc) until ``stop`` is set."""
    while not stop.is_set():
        wake = core.wake_in_s(wall_s())
        timeout = MAX_WAIT_S if wake is None else min(MAX_WAIT_S, wake)
        ready, _, _ = select.select(server.filenos(), [], [], timeout)
        try:
            if ready:
                server.exchange(core, on_frame)
            else:
                server.send(core.on_idle(wall_s()), on_frame)
        except Exception as e:  # the physics thread outlives any one failure; counted
            server.errors += 1
            _rlog.error("frame", "firmware frame failed (%d so far): %r", server.errors, e)
