"""What a flight taps on the stack's bus, by camera frame k: the MPC's setpoint, status and
the fused estimate it acted on (frame_seq), the sim's ground truth (by stamp), the
estimator's output and the bridge's fcu/status. The scored part of the flight is read
from it (``scored``): nothing here runs or mirrors a node."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from schemas.messages import AttitudeSetpoint, ControllerStatus, GroundTruth, StateEstimate, VehicleStatus, VoEstimate
from services.mpc.phases import TAKEOFF_FLAG
from services.mpc.reference import MinJerkTrajectory


@dataclass
class FlightLog:
    """Per scored frame k: time since the reference started [s], true and estimated state
    at t_s,k, reference, input u_k, the mode frame k was processed in, MPC status fields."""

    t_s: list[float] = field(default_factory=list)
    x_true: list[np.ndarray] = field(default_factory=list)
    x_hat: list[np.ndarray] = field(default_factory=list)
    x_ref: list[np.ndarray] = field(default_factory=list)
    u: list[np.ndarray] = field(default_factory=list)
    mode: list[int] = field(default_factory=list)
    fallback: list[str] = field(default_factory=list)
    solve_ms: list[float] = field(default_factory=list)
    tracking_cost: list[float] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


class FlightRecorder:
    """The taps (``attach``) and the scored frames (``scored``)."""

    def __init__(self) -> None:
        self.setpoints: dict[int, AttitudeSetpoint] = {}
        self.status: dict[int, ControllerStatus] = {}
        self.estimates: dict[int, StateEstimate] = {}
        self.truth: dict[int, GroundTruth] = {}
        self.vo: list[VoEstimate] = []
        self.fcu: list[VehicleStatus] = []
        self.reference_frames = 0      # statuses of frames flown on the reference

    def attach(self, tap) -> None:
        """tap(what, callback): LockstepStack.tap or a Zenoh bus's subscribe."""
        tap(AttitudeSetpoint, lambda m: self.setpoints.__setitem__(m.frame_seq, m))
        tap(ControllerStatus, self.on_status)
        tap(StateEstimate, lambda m: self.estimates.__setitem__(m.frame_seq, m))
        tap(GroundTruth, lambda m: self.truth.__setitem__(m.stamp_ns, m))
        tap(VoEstimate, self.vo.append)
        tap(VehicleStatus, self.fcu.append)

    def on_status(self, m: ControllerStatus) -> None:
        self.status[m.frame_seq] = m
        if TAKEOFF_FLAG not in m.flags:
            self.reference_frames += 1

    def reference_start_ns(self) -> int | None:
        """t0: the stamp of the first frame flown on the reference."""
        ks = [k for k, s in self.status.items() if TAKEOFF_FLAG not in s.flags]
        return self.status[min(ks)].stamp_ns if ks else None

    def failsafe(self) -> str:
        """The bridge's failsafe reason ("" while none is active)."""
        return self.fcu[-1].failsafe if self.fcu else ""

    def scored(self, n: int, trajectory: MinJerkTrajectory, q_diag: np.ndarray) -> FlightLog:
        """The first n frames flown on the reference (fewer when the bridge failed safe
        before: then the MPC's setpoints no longer fly the vehicle); u_k is the previous input for a frame
        the MPC sent none for (a NaN estimate: the bridge kept the last one)."""
        ks = sorted(k for k, s in self.status.items() if TAKEOFF_FLAG not in s.flags)[:n]
        if not ks:
            raise RuntimeError("no frame was flown on the reference")
        t0 = self.status[ks[0]].stamp_ns
        lg, u_prev = FlightLog(), np.zeros(3)
        for k in ks:
            st = self.status[k]
            truth = self.truth.get(st.stamp_ns)
            if truth is None:
                raise RuntimeError(f"no sim/truth stamped at frame {k}'s instant {st.stamp_ns} ns")
            est = self.estimates.get(k)
            sp = self.setpoints.get(k)
            u = np.array([sp.roll_rad, sp.pitch_rad, sp.thrust_accel_mps2]) if sp is not None else u_prev
            t = (st.stamp_ns - t0) * 1e-9
            x_true = np.r_[truth.position_ned_m, truth.velocity_ned_mps]
            x_ref = trajectory.sample(t)
            e = x_true - x_ref
            lg.t_s.append(t)
            lg.x_true.append(x_true)
            lg.x_hat.append(np.r_[est.position_ned_m, est.velocity_ned_mps] if est is not None else np.full(6, np.nan))
            lg.x_ref.append(x_ref)
            lg.u.append(u)
            lg.mode.append(sp.mode_id if sp is not None else st.chosen_mode)
            lg.fallback.append(st.fallback)
            lg.solve_ms.append(1e3 * sum(st.solve_time_s))
            lg.tracking_cost.append(float(e @ (q_diag * e)))
            u_prev = u
        return lg

    def late_since(self, t0_ns: int) -> tuple[int, int]:
        """(setpoints the bridge applied late in the whole flight, of which since t0_ns)."""
        if not self.fcu:
            return 0, 0
        before = [s.late_setpoints for s in self.fcu if s.stamp_ns < t0_ns]
        total = self.fcu[-1].late_setpoints
        return total, total - (before[-1] if before else 0)

    def vo_since(self, t0_ns: int) -> list[VoEstimate]:
        return [v for v in self.vo if v.stamp_ns >= t0_ns]
