"""A UDP relay on the MAVLink link between the bridge and the sim, for the fault campaign:
the link can be cut (every datagram dropped, both ways) and everything the bridge sends to
the autopilot is logged as it passes (the audit of "what reached the autopilot").

  sim (its offboard port) <-> relay.sim_port | relay's bridge-side socket <-> bridge udpin

The sim sends to ``sim_port`` (its --offboard-port); the relay forwards to the bridge from
its own bridge-side socket, and forwards the bridge's answers to the last sim address seen.
"""
from __future__ import annotations

import os
import selectors
import socket
import threading
import time
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402


@dataclass
class Sent:
    """One SET_ATTITUDE_TARGET the bridge sent to the autopilot: when it passed [monotonic s],
    its attitude quaternion (w, x, y, z), its thrust, whether the relay forwarded it."""

    t_s: float
    q: tuple[float, float, float, float]
    thrust: float
    forwarded: bool


class MavRelay:
    """``cut(seconds)`` drops both directions for that long; ``sent`` is the bridge's
    SET_ATTITUDE_TARGETs (forwarded or dropped by a cut), ``kinds`` counts every message id
    the bridge sent."""

    def __init__(self, bridge_port: int, sim_port: int = 0) -> None:
        """sim_port: the port the autopilot sends to (0: a free one, told to the sim as its
        --offboard-port; PX4 SITL instance N sends to 14540 + N, so the relay takes that one)."""
        self.bridge = ("127.0.0.1", bridge_port)
        self.sim_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sim_side.bind(("127.0.0.1", sim_port))
        self.bridge_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.bridge_side.bind(("127.0.0.1", 0))
        self.sim_addr: tuple[str, int] | None = None
        self.sent: list[Sent] = []
        self.kinds: dict[str, int] = {}
        self._cut_until = 0.0
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mav-relay", daemon=True)
        self._thread.start()

    @property
    def sim_port(self) -> int:
        return self.sim_side.getsockname()[1]

    def cut(self, seconds: float) -> None:
        """Drop every datagram, both ways, for ``seconds`` from now."""
        self._cut_until = time.monotonic() + seconds

    def cutting(self) -> bool:
        return time.monotonic() < self._cut_until

    def inject_to_sim(self, data: bytes) -> None:
        """Bytes to the sim from the relay's own address, the one its link is locked to (a
        man in the middle on the wire: only signing tells them apart)."""
        if self.sim_addr is not None:
            self._send(self.sim_side, data, self.sim_addr)

    def inject_to_bridge(self, data: bytes) -> None:
        """Bytes to the bridge from the address it is locked to (the autopilot's, as it sees it)."""
        self._send(self.bridge_side, data, self.bridge)

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.sim_side, selectors.EVENT_READ)
        sel.register(self.bridge_side, selectors.EVENT_READ)
        while not self._stop.is_set():
            for key, _ in sel.select(0.1):
                try:
                    data, addr = key.fileobj.recvfrom(65535)  # type: ignore[union-attr]
                except OSError:
                    continue
                cut = self.cutting()
                if key.fileobj is self.sim_side:
                    self.sim_addr = addr
                    if not cut:
                        self._send(self.bridge_side, data, self.bridge)
                elif addr == self.bridge:
                    self._log(data, forwarded=not cut)
                    if not cut and self.sim_addr is not None:
                        self._send(self.sim_side, data, self.sim_addr)
        sel.close()

    @staticmethod
    def _send(sock: socket.socket, data: bytes, addr) -> None:
        try:
            sock.sendto(data, addr)
        except OSError:
            pass  # the other side is down (a killed process): the datagram is lost, as on a radio

    def _log(self, data: bytes, forwarded: bool) -> None:
        now = time.monotonic()
        for m in self._parser.parse_buffer(data) or []:
            kind = m.get_type()
            self.kinds[kind] = self.kinds.get(kind, 0) + 1
            if kind == "SET_ATTITUDE_TARGET":
                w, x, y, z = (float(c) for c in m.q)
                self.sent.append(Sent(now, (w, x, y, z), float(m.thrust), forwarded))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sim_side.close()
        self.bridge_side.close()
