"""Offline design of every mode pair: models, candidate gains, tightened boxes Z_j,
invariant sets C and terminal sets Z_f (the report's Appendix X-A/B), per axis.

A ``Design`` holds, for each (current mode i, horizon mode j), the boxes of
Z_j(eps_i, eps_j) for j = 0..N over (p, v, u) per axis and the terminal polytopes
Z_f(eps_i, eps_j). ``kind`` selects what the margins account for:
"robust" (eq. 13, RAMPC / fixed-mode RMPC / error-aware), "stochastic" (eq. 32-33,
SAMPC), "classical" (zero delay, no W, no E: the separation-of-concerns baseline).
Every other kind's model of mode i has the delay delta_i + L (the downstream latency
budget, services/mpc/latency.py).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from schemas.profile import ContractProfile, Mode
from services.mpc.config import MpcConfig
from services.mpc.discretisation import DelayModel, discretise
from services.mpc.gains import choose_gain, closed_loop, lqr_gain, stage_weights
from services.mpc.invariant import EmptySetError, robust_invariant, terminal_set
from services.mpc.latency import actuation_delay_s
from services.mpc.model import AXIS_INPUT, continuous_model
from services.mpc.polytope import GeneratorSet, HPolytope
from services.mpc.sets import AXES, AxisModel, axis_model, error_box, w_hat, z_box
from services.mpc.tightening import margins
from services.mpc.tracking_set import tracking_invariant, tracking_terminal

Kind = Literal["robust", "stochastic", "classical"]
MarginFn = Callable[[AxisModel, np.ndarray, Mode, Mode, int], np.ndarray]


@dataclass
class ModeDesign:
    """One mode: delay model, per-axis models and gains K (3 axes x 3), invariant sets.
    delta_s: the model's delay, delta_i + L (services/mpc/latency.py; 0 for "classical")."""

    mode_id: int
    delta_s: float
    power_w: float
    model: DelayModel
    axes: list[AxisModel]
    gains: np.ndarray
    invariant: list[HPolytope]
    #: per axis, P (3x3 over z = (p, v, u_prev)) of the terminal cost z_{N+1}' P z_{N+1} (the
    #: classical baseline's DARE solution; empty for the robust and stochastic designs)
    terminal_cost: list[np.ndarray] = field(default_factory=list)


@dataclass
class PairSets:
    """Sets for current mode i and horizon mode j: lo/hi (N+1, 3 axes, 3) over (p, v, u)."""

    lo: np.ndarray
    hi: np.ndarray
    terminal: list[HPolytope]


@dataclass
class Design:
    kind: str
    horizon: int
    period_s: float
    modes: list[ModeDesign]
    pairs: dict[tuple[int, int], PairSets]

    def volume_m3(self, j: int) -> float:
        """Volume of the position box of Z_N(eps_j, eps_j) [m^3]."""
        ps = self.pairs[(j, j)]
        return float(np.prod(ps.hi[-1, :, 0] - ps.lo[-1, :, 0]))


def _w_pair(config: MpcConfig, kind: Kind, am: AxisModel, mk: Mode, m: Mode, axis: int,
            period_s: float) -> GeneratorSet:
    if kind == "classical":
        return GeneratorSet(())
    return w_hat(config, am, mk, m, axis, period_s)


def robust_margins(config: MpcConfig, kind: Kind, period_s: float, horizon: int) -> MarginFn:
    """Eq. (13) margins (zero for the classical baseline)."""
    def fn(am: AxisModel, k: np.ndarray, mk: Mode, m: Mode, axis: int) -> np.ndarray:
        if kind == "classical":
            return np.zeros((horizon + 1, 3))
        w_same = _w_pair(config, kind, am, m, m, axis, period_s)
        w_switch = _w_pair(config, kind, am, mk, m, axis, period_s)
        return margins(am, k, w_same, w_switch, error_box(config.errors, mk, axis)[0],
                       error_box(config.errors, m, axis)[0], horizon)
    return fn


def _mode_design(config: MpcConfig, kind: Kind, mode: Mode, period_s: float,
                 others: Sequence[Mode] = ()) -> ModeDesign:
    a_c, b_c = continuous_model(config.gravity_mps2)
    delta = 0.0 if kind == "classical" else actuation_delay_s(mode.delta_s, config.downstream_latency_s)
    if delta >= period_s:
        raise ValueError(f"mode {mode.id}: delta + downstream_latency_s = {mode.delta_s} + "
                         f"{config.downstream_latency_s} s is not below the frame period {period_s} s")
    model = discretise(a_c, b_c, period_s, delta)
    axes, gains, costs = [], [], []
    for axis in range(3):
        am = axis_model(model, axis)
        lo, hi = z_box(config, axis)
        w = _w_pair(config, kind, am, mode, mode, axis, period_s)
        e_r = np.zeros(2) if kind == "classical" else error_box(config.errors, mode, axis)[0]
        sw = tuple(_w_pair(config, kind, am, mk, mode, axis, period_s) for mk in others
                   if mk.id != mode.id)
        weights = stage_weights((config.cost.q_pos[axis], config.cost.q_vel[axis]),
                                config.cost.r_input[AXIS_INPUT[axis]])
        if kind == "classical":
            k, p_dare = lqr_gain(am, *weights)
            costs.append(p_dare)
        else:
            k, _ = choose_gain(am, w, (hi - lo) / 2.0, e_r, config.gains.pole_grid, switches=sw,
                               weights=weights)
        axes.append(am)
        gains.append(k)
    return ModeDesign(mode.id, delta, mode.power_w, model, axes, np.array(gains), [], costs)


def hover_point(config: MpcConfig, axis: int) -> np.ndarray:
    """z_c = (centre of the position range, 0, 0): the hover equilibrium the terminal
    law kappa(z) = K (z - z_c) of eq. (17) regulates to (an equilibrium of eq. 10)."""
    lo, hi = z_box(config, axis)
    return np.array([(lo[0] + hi[0]) / 2.0, 0.0, 0.0])


def nominal_terminal(config: MpcConfig) -> list[HPolytope]:
    """The classical baseline's terminal "set": Z itself per axis (x_{N+1} in X, u_N in U),
    no invariance constraint. A maximal invariant set of a disturbance-free design around
    one hover point is no terminal ingredient for tracking: with the deadbeat gain it was a
    +-3 cm cube at the room centre, so the classical MPC had to plan to end there."""
    return [HPolytope.box(*z_box(config, axis)) for axis in range(3)]


def _check_boxes(lo: np.ndarray, hi: np.ndarray, mk: Mode, m: Mode) -> None:
    bad = np.argwhere(hi - lo <= 0.0)
    if bad.size:
        j, axis, comp = bad[0]
        name = ("position", "velocity", "input")[comp]
        raise EmptySetError(
            f"mode {m.id} (from mode {mk.id}): tightened {name} range on axis {AXES[axis]} "
            f"is empty at step j={j}: [{lo[j, axis, comp]:.3f}, {hi[j, axis, comp]:.3f}]")


def build_design(profile: ContractProfile, config: MpcConfig, kind: Kind,
                 margin_fn: MarginFn | None = None) -> Design:
    """All modes and mode pairs; raises EmptySetError naming the mode when a set is empty."""
    period, n = profile.frame_period_s, config.horizon_steps
    modes = profile.usable_modes()
    fn = margin_fn or robust_margins(config, kind, period, n)
    designs = [_mode_design(config, kind, m, period, modes) for m in modes]
    pairs: dict[tuple[int, int], PairSets] = {}
    for m, d in zip(modes, designs, strict=True):
        lo, hi = _pair_boxes(config, d, fn, m, m)
        _check_boxes(lo, hi, m, m)
        if kind == "classical":
            d.invariant = nominal_terminal(config)
            continue
        d.invariant = [_invariant(config, kind, d, m, axis, lo[-1, axis], hi[-1, axis], period)
                       for axis in range(3)]
    for i, mk in enumerate(modes):
        for j, (m, d) in enumerate(zip(modes, designs, strict=True)):
            lo, hi = _pair_boxes(config, d, fn, mk, m)
            _check_boxes(lo, hi, mk, m)
            if config.terminal == "none" and kind != "classical":
                pairs[(i, j)] = PairSets(lo, hi, [HPolytope.box(lo[-1, a], hi[-1, a]) for a in range(3)])
                continue
            terms = []
            for axis, am in enumerate(d.axes):
                l_n = np.linalg.matrix_power(closed_loop(am, d.gains[axis]), n)
                w = _w_pair(config, kind, am, mk, m, axis, period)
                zf = (tracking_terminal(d.invariant[axis], l_n @ am.f_hat, w)
                      if config.terminal == "tracking" and kind != "classical"
                      else terminal_set(d.invariant[axis], l_n, am.f_hat, w))
                if zf.is_empty():
                    raise EmptySetError(f"mode {m.id} (from mode {mk.id}): terminal set Z_f "
                                        f"is empty on axis {AXES[axis]}")
                terms.append(zf)
            pairs[(i, j)] = PairSets(lo, hi, terms)
    return Design(kind, n, period, designs, pairs)


def _invariant(config: MpcConfig, kind: Kind, d: ModeDesign, m: Mode, axis: int, lo_n: np.ndarray,
               hi_n: np.ndarray, period_s: float) -> HPolytope:
    """C of mode m on one axis inside Z_N (lo_n, hi_n): around the hover point (eq. 17), or
    C_t over (z, p_s) with an artificial steady state (terminal = "tracking", tracking_set.py)."""
    am = d.axes[axis]
    phi = closed_loop(am, d.gains[axis])
    l_n_f = np.linalg.matrix_power(phi, config.horizon_steps) @ am.f_hat
    w = _w_pair(config, kind, am, m, m, axis, period_s)
    try:
        if config.terminal == "tracking":
            return tracking_invariant(phi, l_n_f, w, lo_n, hi_n, config.tracking.steady_state_fraction)
        z_c = hover_point(config, axis)
        c0 = robust_invariant(phi, w.mapped(l_n_f), lo_n - z_c, hi_n - z_c)
        return HPolytope(c0.H, c0.h + c0.H @ z_c)
    except EmptySetError as e:
        raise EmptySetError(f"mode {m.id}: axis {AXES[axis]}: {e}") from None


def _pair_boxes(config: MpcConfig, d: ModeDesign, fn: MarginFn, mk: Mode, m: Mode
                ) -> tuple[np.ndarray, np.ndarray]:
    n = config.horizon_steps
    lo = np.zeros((n + 1, 3, 3))
    hi = np.zeros((n + 1, 3, 3))
    for axis, am in enumerate(d.axes):
        z_lo, z_hi = z_box(config, axis)
        mar = fn(am, d.gains[axis], mk, m, axis)
        lo[:, axis] = z_lo[None, :] + mar
        hi[:, axis] = z_hi[None, :] - mar
    return lo, hi
