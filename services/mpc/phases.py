"""The flight phases of the MPC node, driven by operator commands (a core: time passed in).

  idle       on the ground, before any command: estimates are followed, nothing is sent
             (the reference's start is in the air: tracking it from the ground would
             saturate the thrust).
  takeoff    command ``takeoff`` (value: climb time [s], 0 = DEFAULT_TAKEOFF_S): the
             take-off law (takeoff.py) climbs from where the vehicle is to the reference's
             start r(0) and holds there; the contract stays the one in force.
  reference  command ``start``: the contract MPC tracks r(t - t0), t0 = the stamp of the
             first frame taken at or after the command. The reference clock starts there
             and nowhere else (never at the first estimate).
"""
from __future__ import annotations

import numpy as np

from schemas.messages import AttitudeSetpoint, Contract, ControllerStatus
from schemas.profile import ContractProfile
from services.mpc.takeoff import takeoff_input, takeoff_target

IDLE, TAKEOFF, REFERENCE = "idle", "takeoff", "reference"
#: climb time of a ``takeoff`` command without a value [s]
DEFAULT_TAKEOFF_S = 3.0
#: ControllerStatus.flags entry of every frame flown by the take-off law
TAKEOFF_FLAG = "takeoff"


class FlightPhases:
    """Which law flies frame k (see the module doc). goal: r(0) = [p (3), v (3)]."""

    def __init__(self, goal: np.ndarray) -> None:
        self.goal = np.asarray(goal, float)
        self.phase = IDLE
        self.start_ns: int | None = None      # t0, once the reference runs
        self.had_estimate = False             # a finite estimate was ever seen
        self.takeoff_s = DEFAULT_TAKEOFF_S
        self._climb_from: tuple[int, np.ndarray] | None = None   # (stamp, position) of the climb's start
        self._start_after_ns: int | None = None

    def command_takeoff(self, duration_s: float) -> tuple[bool, str]:
        if self.phase == REFERENCE or self._start_after_ns is not None:
            return False, "the reference has started: no take-off now"
        self.phase, self._climb_from = TAKEOFF, None
        self.takeoff_s = duration_s if duration_s > 0.0 else DEFAULT_TAKEOFF_S
        alt = -self.goal[2]
        return True, f"take-off to the reference start ({alt:.2f} m up) in {self.takeoff_s:g} s"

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
        if self.phase == TAKEOFF and self._climb_from is None and finite:
            self._climb_from = (stamp_ns, np.asarray(x_hat[:3], float).copy())
        self.had_estimate |= finite
        return self.phase

    @property
    def blind(self) -> bool:
        """Taking off without ever having had an estimate (the VO sees nothing on the ground)."""
        return self.phase == TAKEOFF and not self.had_estimate

    def takeoff_u(self, stamp_ns: int, x_hat: np.ndarray) -> np.ndarray:
        """u of the take-off law at t_s,k: the cosine climb from the first estimate after the
        command toward r(0), then hold there."""
        if self._climb_from is None:
            return takeoff_input(np.asarray(x_hat, float), self.goal, self.had_estimate)
        t0_ns, p0 = self._climb_from
        target = takeoff_target((stamp_ns - t0_ns) * 1e-9, self.takeoff_s, p0, self.goal[:3])
        return takeoff_input(np.asarray(x_hat, float), target, self.had_estimate)


def takeoff_messages(profile: ContractProfile, controller: str, u: np.ndarray, stamp_ns: int, frame_seq: int,
                     mode_id: int) -> tuple[AttitudeSetpoint, Contract, ControllerStatus]:
    """What the node sends for a take-off frame: u applied at t_s,k + delta_k (LET, as the
    MPC's own setpoints), the same contract for frame k+1, a status flagged TAKEOFF_FLAG."""
    m = profile.mode(mode_id)
    sp = AttitudeSetpoint(stamp_ns=stamp_ns, roll_rad=float(u[0]), pitch_rad=float(u[1]),
                          thrust_accel_mps2=float(u[2]), apply_at_ns=stamp_ns + int(round(m.delta_s * 1e9)),
                          frame_seq=frame_seq, mode_id=mode_id)
    contract = Contract(stamp_ns=stamp_ns, mode_id=mode_id, from_frame_seq=frame_seq + 1, delta_s=m.delta_s,
                        epsilon_m=m.epsilon_m)
    n = len(profile.usable_modes())
    status = ControllerStatus(stamp_ns=stamp_ns, frame_seq=frame_seq, chosen_mode=mode_id, costs=[0.0] * n,
                              feasible=[False] * n, solve_time_s=[0.0] * n, controller=controller,
                              flags=[TAKEOFF_FLAG])
    return sp, contract, status
