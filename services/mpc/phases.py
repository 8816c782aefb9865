"""The flight phases of the MPC node, driven by operator commands (a core: time passed in).

  idle       on the ground, before any command: estimates are followed, nothing is sent
             (the reference's start is in the air: tracking it from the ground would
             saturate the thrust).
  takeoff    command ``takeoff`` (value: climb time [s], 0 = DEFAULT_TAKEOFF_S): the
             contract MPC tracks a take-off reference, a minimum-jerk climb from where the
             vehicle is (its first estimate after the command) to the reference's start
             r(0), then a hover there. Below X's altitude floor every mode's QP is
             infeasible and the MPC flies on its feedback fallback until it is in the air.
             Without any estimate yet (a downward camera on the ground sees a blank,
             out-of-focus mat: the VO starts in the air) the node sends a level blind
             climb, BLIND_CLIMB_MPS2 above hover thrust; after a loss, level hover thrust.
  reference  command ``start``: the contract MPC tracks r(t - t0), t0 = the stamp of the
             first frame taken at or after the command. The reference clock starts there
             and nowhere else (never at the first estimate).
"""
from __future__ import annotations

import numpy as np

from schemas.messages import AttitudeSetpoint
from schemas.profile import ContractProfile
from services.mpc.latency import apply_at_ns
from services.mpc.reference import MinJerkTrajectory

IDLE, TAKEOFF, REFERENCE = "idle", "takeoff", "reference"
#: climb time of a ``takeoff`` command without a value [s]
DEFAULT_TAKEOFF_S = 3.0
#: thrust above hover of the blind climb before the first estimate [m/s^2]
BLIND_CLIMB_MPS2 = 1.0
#: ControllerStatus.flags entry of every frame flown on the take-off reference
TAKEOFF_FLAG = "takeoff"


class FlightPhases:
    """Which reference flies frame k (see the module doc). goal: r(0) = [p (3), v (3)]."""

    def __init__(self, goal: np.ndarray) -> None:
        self.goal = np.asarray(goal, float)
        self.phase = IDLE
        self.start_ns: int | None = None      # t0, once the reference runs
        self.had_estimate = False             # a finite estimate was ever seen
        self.takeoff_s = DEFAULT_TAKEOFF_S
        self._climb: tuple[int, MinJerkTrajectory] | None = None   # (stamp it starts at, climb)
        self._start_after_ns: int | None = None

    def command_takeoff(self, duration_s: float) -> tuple[bool, str]:
        if self.phase == REFERENCE or self._start_after_ns is not None:
            return False, "the reference has started: no take-off now"
        self.phase, self._climb = TAKEOFF, None
        self.takeoff_s = duration_s if duration_s > 0.0 else DEFAULT_TAKEOFF_S
        return True, f"take-off to the reference start ({-self.goal[2]:.2f} m up) in {self.takeoff_s:g} s"

    def command_start(self, now_ns: int) -> tuple[bool, str]:
        if self.phase == REFERENCE or self._start_after_ns is not None:
            return False, "the reference has already started"
        self._start_after_ns = now_ns
        return True, f"the reference starts at the first frame stamped at or after t_ns={now_ns}"

    def on_frame(self, stamp_ns: int, x_hat: np.ndarray) -> str:
        """The phase frame k (stamp t_s,k, estimate x_hat) is flown in."""
        finite = bool(np.all(np.isfinite(x_hat)))
        if self._start_after_ns is not None and self.phase != REFERENCE and stamp_ns >= self._start_after_ns:
            self.phase, self.start_ns = REFERENCE, stamp_ns
        if self.phase == TAKEOFF and self._climb is None and finite:
            p0 = np.asarray(x_hat[:3], float)
            climb = MinJerkTrajectory(np.array([0.0, self.takeoff_s]), np.stack([p0, self.goal[:3]]), np.zeros((2, 3)),
                                      "takeoff")
            self._climb = (stamp_ns, climb)
        self.had_estimate |= finite
        return self.phase

    def takeoff_reference(self, stamp_ns: int, steps: int, period_s: float) -> np.ndarray | None:
        """r_0..r_N of the take-off reference at t_s,k ((steps + 1, 6)); None before its
        first estimate."""
        if self._climb is None:
            return None
        t0_ns, climb = self._climb
        return climb.horizon((stamp_ns - t0_ns) * 1e-9, steps, period_s)

    def no_estimate_u(self) -> np.ndarray:
        """u of a take-off frame without an estimate: level, a blind climb before the first
        estimate ever, hover thrust after a loss."""
        return np.array([0.0, 0.0, 0.0 if self.had_estimate else BLIND_CLIMB_MPS2])


def no_estimate_setpoint(profile: ContractProfile, u: np.ndarray, stamp_ns: int, frame_seq: int,
                         mode_id: int, downstream_latency_s: float) -> AttitudeSetpoint:
    """The setpoint of a take-off frame without an estimate, applied at t + delta_k + L (LET,
    as the MPC's own setpoints; L: the downstream latency budget [s])."""
    apply_at = apply_at_ns(stamp_ns, profile.mode(mode_id).delta_s, downstream_latency_s)
    return AttitudeSetpoint(stamp_ns=stamp_ns, roll_rad=float(u[0]), pitch_rad=float(u[1]),
                            thrust_accel_mps2=float(u[2]), apply_at_ns=apply_at, frame_seq=frame_seq,
                            mode_id=mode_id)
