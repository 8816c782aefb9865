"""A TCP relay between the bridge and a firmware's MAVLink TCP port (ArduCopter SITL SERIAL0),
whose link can be cut: ``cut(seconds)`` silences both directions (every byte read is
dropped, the connections stay open), as a radio link that loses its signal and comes back.

The bridge connects to ``port``; each connection is joined to a new one to ``upstream``
(refused while the firmware is not listening: the downstream connection is closed and the
bridge's transport retries). One pair at a time; a new bridge connection replaces it.
``dropped`` counts the bytes a cut swallowed, per direction.
"""
from __future__ import annotations

import select
import socket
import threading
import time


class TcpRelay:
    """``with TcpRelay(upstream_port) as relay:`` the bridge connects to ``relay.port``."""

    def __init__(self, upstream_port: int, host: str = "127.0.0.1") -> None:
        self.upstream = (host, upstream_port)
        self.server = socket.create_server((host, 0))
        self.port = self.server.getsockname()[1]
        self.dropped = {"to_firmware": 0, "to_bridge": 0}
        self.connections = 0
        self._cut_until = 0.0
        self._stop = threading.Event()
        self._pair: tuple[socket.socket, socket.socket] | None = None
        self._thread = threading.Thread(target=self._run, name="tcp-relay", daemon=True)

    def __enter__(self) -> TcpRelay:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._close_pair()
        self.server.close()

    def cut(self, seconds: float) -> None:
        """Silence both directions for ``seconds`` from now."""
        self._cut_until = time.monotonic() + seconds

    def cutting(self) -> bool:
        return time.monotonic() < self._cut_until

    def _close_pair(self) -> None:
        if self._pair is not None:
            for s in self._pair:
                s.close()
            self._pair = None

    def _accept(self) -> None:
        down, _ = self.server.accept()
        try:
            up = socket.create_connection(self.upstream, timeout=1.0)
        except OSError:
            down.close()
            return
        self._close_pair()
        for s in (down, up):
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._pair = (down, up)
        self.connections += 1

    def _forward(self, src: socket.socket, dst: socket.socket, direction: str) -> bool:
        """One read from src to dst (dropped while cut); False when src closed."""
        data = src.recv(65536)
        if not data:
            return False
        if self.cutting():
            self.dropped[direction] += len(data)
        else:
            dst.sendall(data)
        return True

    def _run(self) -> None:
        while not self._stop.is_set():
            socks = [self.server, *(self._pair or ())]
            ready, _, _ = select.select(socks, [], [], 0.1)
            for s in ready:
                if s is self.server:
                    self._accept()
                    continue
                if self._pair is None or s not in self._pair:
                    continue
                down, up = self._pair
                try:
                    alive = self._forward(s, up if s is down else down, "to_firmware" if s is down else "to_bridge")
                except OSError:
                    alive = False
                if not alive:
                    self._close_pair()
