"""The MPC node: on each StateEstimate for frame k (kind "frame"), fly frame k in the
phase the operator commands chose (phases.py): nothing on the ground (idle), the contract
MPC on a take-off reference after ``takeoff`` (a climb from where the vehicle is to the
reference's start), the contract MPC on the reference after ``start`` (reference clock
t0 = the first frame stamped at or after the command). Each flown frame gives an AttitudeSetpoint
(apply_at_ns = t_s,k + delta_k + L, L the
downstream latency budget of the config), the Contract for frame k+1 and a ControllerStatus.
The previous input u_{k-1} is the last one this node sent."""
from __future__ import annotations

import msgspec
import numpy as np

from schemas.messages import AttitudeSetpoint, Command, Contract, ContractViolation, ControllerStatus, StateEstimate
from schemas.profile import load_profile
from services.mpc.config import MpcConfig, with_error_source
from services.mpc.controller import ContractController
from services.mpc.mode_gate import ModeGate
from services.mpc.phases import IDLE, TAKEOFF, TAKEOFF_FLAG, FlightPhases, no_estimate_setpoint
from services.runtime.node import Node, run_node

#: frame periods without an estimate after which a take-off frame is flown without one
GAP_FRAMES = 2
#: estimates in increasing frame_seq, all at or below the last flown frame, after which the
#: estimator is taken as restarted (or the last flown frame as forged) and followed again
RESYNC_FRAMES = 3


class MpcNode(Node):
    """contract MPC node (RAMPC / SAMPC / error-aware / baselines)"""

    service = "mpc"
    config_type = MpcConfig

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--profile", metavar="FILE",
                            help="contract profile (overrides the config's `profile_path`)")
        parser.add_argument("--error-source", choices=["estimator", "fused"],
                            help="what the error sets bound (overrides the config's errors.source)")

    def setup(self) -> None:
        profile_path = getattr(self.args, "profile", None) or self.config.profile_path
        source = getattr(self.args, "error_source", None)
        self.config = msgspec.structs.replace(self.config, profile_path=profile_path,
                                              errors=with_error_source(self.config.errors, source))
        self.profile = load_profile(profile_path)
        self.core = ContractController(self.config, self.profile)
        self.phases = FlightPhases(self.core.trajectory.sample(0.0))
        self.u_prev = np.zeros(3)
        usable = {m.id: m for m in self.core.modes}  # a profile may mark initial_mode dominated: then the most accurate
        self.mode_k = (self.config.initial_mode if self.config.initial_mode in usable
                       else min(usable.values(), key=lambda m: m.epsilon_m).id)
        self.last_frame = -1
        self._gap_timer = False
        self._last_estimate_ns: int | None = None   # stack time the last frame estimate came
        self._gap_seq = -1                            # frame_seq of the last no-estimate setpoint
        self._behind: tuple[int, int] | None = None   # (count, last frame_seq) of estimates behind last_frame
        self.pub_sp = self.publisher(AttitudeSetpoint)
        self.pub_contract = self.publisher(Contract)
        self.pub_status = self.publisher(ControllerStatus)
        self.subscribe(StateEstimate, self.on_estimate, latest=True)
        self.gate = ModeGate()  # modes the VO's contract monitor reports broken are not chosen
        self._last_status: ControllerStatus | None = None
        self.subscribe(ContractViolation, self.on_violation)

    def on_command(self, cmd: Command) -> tuple[bool, str] | None:
        if cmd.verb == "takeoff":
            ok, text = self.phases.command_takeoff(cmd.value)
            if ok and not self._gap_timer:
                self._gap_timer = True
                self.every(self.profile.frame_period_s, self.gap_tick)
            return ok, text
        if cmd.verb == "start":
            return self.phases.command_start(self.clock.now_ns())
        return None

    def on_estimate(self, msg: StateEstimate) -> None:
        if msg.kind != "frame" or (msg.frame_seq <= self.last_frame and not self._resync(msg.frame_seq)):
            self.ratelog.warning("ignored", "ignoring estimate (kind %s, frame %d <= %d)",
                                 msg.kind, msg.frame_seq, self.last_frame)
            return
        self.last_frame, self._behind = msg.frame_seq, None
        self._last_estimate_ns = self.clock.now_ns()
        x_hat = np.array(msg.position_ned_m + msg.velocity_ned_mps, float)
        mode_k = msg.mode_id if msg.mode_id in {m.id for m in self.core.modes} else self.mode_k
        phase = self.phases.on_frame(msg.stamp_ns, x_hat)
        if phase == IDLE:
            return
        ref = None
        if phase == TAKEOFF:
            ref = self.phases.takeoff_reference(msg.stamp_ns, self.core.design.horizon, self.profile.frame_period_s)
            if ref is None or not np.all(np.isfinite(x_hat)):
                u = self.phases.no_estimate_u()
                self._send(no_estimate_setpoint(self.profile, u, msg.stamp_ns, msg.frame_seq, mode_k,
                                                self.config.downstream_latency_s), u)
                return
        else:
            self.core.start_ns = self.phases.start_ns
        out = self.core.step(x_hat, msg.stamp_ns, msg.frame_seq, mode_k, self.u_prev, ref=ref)
        out = self.gate.apply(out, [m.mode_id for m in self.core.design.modes], self.profile)
        status = out.status
        if phase == TAKEOFF:
            status = msgspec.structs.replace(status, flags=[*status.flags, TAKEOFF_FLAG])
        else:
            self.health.flag("mpc_fallback", bool(status.fallback))
            self.health.flag("nan_estimate", "nan_estimate" in status.flags)
        self._send(out.setpoint, out.u, out.contract, status)

    def on_violation(self, msg: ContractViolation) -> None:
        """The gate learns the verdict. A violation of the mode in force is answered at once
        with a Contract for the VO's next frame (the allowed mode of least cost at the last
        step, ModeGate.choose), not at the next fused estimate: a lost mode gives none."""
        self.gate.on_violation(msg)
        st = self._last_status
        if not msg.violated or msg.mode_id != self.mode_k or st is None:
            return
        mode = self.gate.choose(self.mode_k, [m.mode_id for m in self.core.design.modes], st.costs, st.feasible)
        if mode == self.mode_k:
            return
        contract = self.core.contract(self.clock.now_ns(), max(msg.frame_seq, self.last_frame), mode)
        self.ratelog.warning("blocked", "mode %d breaks its contract (%s): contract for mode %d from frame %d",
                             msg.mode_id, msg.reason, mode, contract.from_frame_seq)
        self._send(None, None, contract)

    def _resync(self, frame_seq: int) -> bool:
        """Reset rule of the frame order: RESYNC_FRAMES estimates behind the last flown frame,
        each after the previous one, are a restarted estimator (or that frame was forged, e.g.
        frame_seq = 10^6): follow them from now on, rather than being silenced for good."""
        run = self._behind
        self._behind = (run[0] + 1, frame_seq) if run is not None and frame_seq > run[1] else (1, frame_seq)
        if self._behind[0] < RESYNC_FRAMES:
            return False
        self.ratelog.warning("resync", "frame_seq went back from %d to %d for %d estimates: following them",
                             self.last_frame, frame_seq, RESYNC_FRAMES)
        self._gap_seq = -1
        return True

    def _send(self, sp: AttitudeSetpoint | None, u, contract: Contract | None = None,
              status: ControllerStatus | None = None) -> None:
        if sp is not None:
            self.pub_sp.put(sp)
            self.u_prev = np.asarray(u, float)
        if contract is not None:
            self.mode_k = contract.mode_id
            self.pub_contract.put(contract)
        if status is not None:
            self._last_status = status
            self.pub_status.put(status)

    def gap_tick(self, now_ns: int) -> None:
        """Every frame period of a take-off: when no estimate came for GAP_FRAMES frame periods
        (none yet, or the estimator lost track), the no-estimate input (level; a blind climb
        before the first fix, hover thrust after a loss), applied one delta + L later like every
        setpoint. (Not one period: a contract switch moves the estimates' arrival phase.)"""
        last = self._last_estimate_ns
        gap_ns = GAP_FRAMES * int(round(self.profile.frame_period_s * 1e9))
        if self.phases.phase != TAKEOFF or (last is not None and now_ns - last < gap_ns):
            return
        # frame_seq after every setpoint sent (the bridge admits increasing ones only), without
        # claiming the estimator's frames: its estimates, when they resume, are flown as they come
        self._gap_seq = max(self.last_frame, self._gap_seq) + 1
        u = self.phases.no_estimate_u()
        self._send(no_estimate_setpoint(self.profile, u, now_ns, self._gap_seq, self.mode_k,
                                        self.config.downstream_latency_s), u)


def main(argv: list[str]) -> int:
    return run_node(MpcNode, argv, prog="contractflight mpc run")
