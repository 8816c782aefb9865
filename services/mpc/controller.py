"""The per-step core of the contract MPC, called by the node and the experiment runner:

    ctl = ContractController(config, profile)          # sets from the cache
    out = ctl.step(x_hat, t_s_ns, frame_seq, mode_k, u_prev)
    out.setpoint   # AttitudeSetpoint (apply_at_ns = t_s,k + delta_k + L) or None (NaN estimate)
    out.contract   # Contract for frame k+1 (from_frame_seq = frame_seq + 1)
    out.status     # ControllerStatus (per-mode costs, feasibility, solve times, fallback)

x_hat: [p_n, p_e, p_d, v_n, v_e, v_d] at t_s,k; mode_k: the mode id frame k was processed
under; u_prev: the input applied during frame k until t_s,k + delta_k + L (L: the
downstream latency budget, services/mpc/latency.py).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from schemas.messages import AttitudeSetpoint, Contract, ControllerStatus
from schemas.profile import ContractProfile
from services.mpc.baselines import classical_selector, fixed_rmpc_selector, mode_index
from services.mpc.cache import cached_design
from services.mpc.config import MpcConfig
from services.mpc.error_aware import error_costs
from services.mpc.fallback import Plan, clamp_input, estimate_is_valid, feedback_input, input_bounds, shifted_input
from services.mpc.latency import apply_at_ns
from services.mpc.modesets import Design, Kind, build_design
from services.mpc.rampc import ModeSelector
from services.mpc.reference import MinJerkTrajectory, load_trajectory, reference_positions
from services.mpc.sampc import sampc_margins
from services.mpc.selection import latency_costs

log = logging.getLogger(__name__)

DESIGN_KIND: dict[str, Kind] = {"rampc": "robust", "error_aware": "robust", "fixed_rmpc": "robust",
               "sampc": "stochastic", "classical": "classical", "latency_aware": "robust"}


def load_design(profile: ContractProfile, config: MpcConfig, kind: Kind) -> Design:
    """The offline sets of one kind, from the cache when possible."""
    def builder(p, c, k):
        fn = sampc_margins(c, p.frame_period_s) if k == "stochastic" else None
        return build_design(p, c, k, fn)
    return cached_design(profile, config, kind, builder)


def make_selector(design: Design, profile: ContractProfile, config: MpcConfig,
                  reference_ned_m: np.ndarray | None = None) -> ModeSelector:
    kind = config.controller
    if kind == "fixed_rmpc":
        return fixed_rmpc_selector(design, config, config.fixed_mode)
    if kind == "classical":
        return classical_selector(design, config, config.fixed_mode, reference_ned_m)
    extra: np.ndarray | None = None
    if kind == "latency_aware":
        extra = latency_costs(design, profile.usable_modes(), config)
    elif kind == "error_aware":
        extra = error_costs(design, profile.usable_modes(), config)
    return ModeSelector(design, config, extra_cost=extra)


@dataclass
class StepOutput:
    setpoint: AttitudeSetpoint | None
    contract: Contract
    status: ControllerStatus
    u: np.ndarray | None


class ContractController:
    """RAMPC / SAMPC / error-aware / baselines behind one step() (see module doc)."""

    def __init__(self, config: MpcConfig, profile: ContractProfile,
                 trajectory: MinJerkTrajectory | None = None, design: Design | None = None,
                 start_ns: int | None = None):
        self.config = config
        self.profile = profile
        self.modes = profile.usable_modes()
        self.design = design or load_design(profile, config, DESIGN_KIND[config.controller])
        self.trajectory = trajectory or load_trajectory(config.trajectory)
        self.selector = make_selector(self.design, profile, config, reference_positions(self.trajectory))
        self.start_ns = start_ns
        self.plan: Plan | None = None
        self.period_s = profile.frame_period_s
        self._bounds = input_bounds(config)
        self._index = {m.mode_id: i for i, m in enumerate(self.design.modes)}
        self._by_id = {m.id: m for m in profile.modes}

    def reference(self, t_s_ns: int) -> np.ndarray:
        if self.start_ns is None:
            self.start_ns = t_s_ns
        t = (t_s_ns - self.start_ns) * 1e-9
        return self.trajectory.horizon(t, self.design.horizon, self.period_s)

    def step(self, x_hat: np.ndarray, t_s_ns: int, frame_seq: int, mode_k: int,
             u_prev: np.ndarray, ref: np.ndarray | None = None) -> StepOutput:
        x_hat = np.asarray(x_hat, float)
        u_prev = np.asarray(u_prev, float)
        i = self._index[mode_k] if mode_k in self._index else mode_index(self.design, mode_k)
        flags: list[str] = []
        if not np.all(np.isfinite(u_prev)) or u_prev.shape != (3,):
            flags.append("bad_u_prev")
            u_prev = np.zeros(3)
        if not estimate_is_valid(x_hat):
            return self._no_setpoint(t_s_ns, frame_seq, mode_k, flags + ["nan_estimate"])
        ref = self.reference(t_s_ns) if ref is None else ref
        if not self.selector.in_z0(x_hat, u_prev, i):
            flags.append("outside_z0")
        sel = self.selector.step(x_hat, u_prev, i, ref)
        fallback = ""
        best = sel.results[sel.best] if sel.best >= 0 else None
        if best is not None:
            u = best.u[0]
            self.plan = Plan(best.u, frame_seq)
            next_mode = self.design.modes[sel.best].mode_id
        else:
            flags.append("infeasible")
            next_mode = mode_k
            u = shifted_input(self.plan, frame_seq)
            fallback = "shifted"
            if u is None:
                u = feedback_input(self.design.modes[i].gains, x_hat, u_prev, ref[0])
                fallback = "feedback"
        u, clamped = clamp_input(u, self.config, self._bounds)
        if clamped:
            flags.append("clamped")
        return self._output(u, t_s_ns, frame_seq, mode_k, next_mode, sel, fallback, flags)

    def contract(self, t_s_ns: int, frame_seq: int, mode_id: int) -> Contract:
        """The Contract for mode ``mode_id`` from frame frame_seq + 1 (its delta and epsilon)."""
        m = self._by_id.get(mode_id) or self.profile.mode(mode_id)
        return Contract(stamp_ns=t_s_ns, mode_id=mode_id, from_frame_seq=frame_seq + 1,
                        delta_s=m.delta_s, epsilon_m=m.epsilon_m)

    def _no_setpoint(self, t_s_ns: int, frame_seq: int, mode_k: int, flags: list[str]
                     ) -> StepOutput:
        n = len(self.modes)
        status = ControllerStatus(stamp_ns=t_s_ns, frame_seq=frame_seq, chosen_mode=mode_k,
                                  costs=[float("inf")] * n, feasible=[False] * n,
                                  solve_time_s=[0.0] * n, controller=self.config.controller,
                                  fallback="hold", flags=flags)
        return StepOutput(None, self.contract(t_s_ns, frame_seq, mode_k), status, None)

    def _output(self, u, t_s_ns, frame_seq, mode_k, next_mode, sel, fallback, flags
                ) -> StepOutput:
        m = self._by_id.get(mode_k) or self.profile.mode(mode_k)
        at_ns = apply_at_ns(t_s_ns, m.delta_s, self.config.downstream_latency_s)
        sp = AttitudeSetpoint(stamp_ns=t_s_ns, roll_rad=float(u[0]), pitch_rad=float(u[1]),
                              thrust_accel_mps2=float(u[2]), apply_at_ns=at_ns,
                              frame_seq=frame_seq, mode_id=mode_k)
        res = sel.results
        status = ControllerStatus(
            stamp_ns=t_s_ns, frame_seq=frame_seq, chosen_mode=next_mode,
            costs=[float(c) for c in sel.totals],
            feasible=[bool(r is not None and r.ok) for r in res],
            solve_time_s=[float(r.solve_time_s) if r is not None else 0.0 for r in res],
            controller=self.config.controller, fallback=fallback, flags=flags)
        return StepOutput(sp, self.contract(t_s_ns, frame_seq, next_mode), status, u)
