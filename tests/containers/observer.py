"""The test's view of the containerised stack: a Zenoh client session from the host to the
router container (at its address on the stack's network), recording truth, the bridge's
vehicle status and the MPC's status, watching liveliness, sending operator commands."""
from __future__ import annotations

import threading
import time

import numpy as np

from schemas.messages import CommandReply, ControllerStatus, GroundTruth, VehicleStatus
from schemas.stack import ZenohConfig
from services.mpc.reference import MinJerkTrajectory
from services.runtime.bus import Bus
from services.runtime.cmd_cmd import send_command
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.session import open_session

#: ControllerStatus.flags of a frame flown by the take-off law (services/mpc/phases.py)
TAKEOFF_FLAG = "takeoff"


class Observer:
    """Records the stack's topics while open (a context manager)."""

    def __init__(self, router_endpoint: str, vehicle: str = "v1") -> None:
        self.session = open_session(ZenohConfig(mode="client", connect=[router_endpoint]))
        self.bus = Bus(self.session, vehicle)
        self.watcher = LivelinessWatcher(self.session, vehicle)
        self.truth: list[GroundTruth] = []
        self.status: list[VehicleStatus] = []
        self.mpc: list[ControllerStatus] = []
        self._lock = threading.Lock()
        for what, sink in ((GroundTruth, self.truth), (VehicleStatus, self.status), (ControllerStatus, self.mpc)):
            self.bus.subscribe(what, self._recorder(sink))

    def _recorder(self, sink: list):
        def record(msg) -> None:
            with self._lock:
                sink.append(msg)
        return record

    def __enter__(self) -> Observer:
        return self

    def __exit__(self, *exc) -> None:
        self.watcher.close()
        self.bus.close()
        self.session.close()

    def wait_alive(self, services: tuple[str, ...], timeout_s: float) -> set[str]:
        """The services of ``services`` not alive after ``timeout_s`` (empty = all are)."""
        deadline = time.monotonic() + timeout_s
        for s in services:
            self.watcher.wait_for(s, True, max(0.0, deadline - time.monotonic()))
        return set(services) - self.watcher.alive()

    def wait_until(self, what, timeout_s: float, period_s: float = 0.05) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if what():
                return True
            time.sleep(period_s)
        return bool(what())

    def command(self, service: str, verb: str, value: float = 0.0) -> CommandReply | None:
        return send_command(self.bus, service, verb, value=value, timeout_s=20.0)

    def last_status(self) -> VehicleStatus | None:
        with self._lock:
            return self.status[-1] if self.status else None

    def failsafe(self) -> str:
        """The bridge's active failsafe ("" = none, or no status yet)."""
        st = self.last_status()
        return st.failsafe if st else ""

    def mode(self) -> str:
        st = self.last_status()
        return st.mode if st else ""

    def altitude_m(self) -> float:
        with self._lock:
            return -self.truth[-1].position_ned_m[2] if self.truth else float("nan")

    def truth_since(self, n: int) -> list[GroundTruth]:
        with self._lock:
            return list(self.truth[n:])

    def reference_start_ns(self, after_ns: int) -> int | None:
        """t0 of the reference: the stamp of the first frame the MPC flew with the reference
        (not the take-off law) at or after ``after_ns``."""
        with self._lock:
            for s in self.mpc:
                if s.stamp_ns >= after_ns and TAKEOFF_FLAG not in s.flags:
                    return s.stamp_ns
        return None


def tracking_error_m(truth: list[GroundTruth], reference: MinJerkTrajectory, t0_ns: int) -> np.ndarray:
    """|p_true(t) - r(t - t0)| [m] for every truth sample inside the reference's duration."""
    t = np.array([(g.stamp_ns - t0_ns) * 1e-9 for g in truth])
    inside = (t >= 0.0) & (t <= reference.duration_s)
    p = np.array([g.position_ned_m for g in truth])[inside]
    r = np.array([reference.sample(ti)[:3] for ti in t[inside]])
    return np.linalg.norm(p - r, axis=1)
