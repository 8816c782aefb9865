"""Do a flight's disturbances lie in the sets the robust MPC was designed for? (Theorem V.1's
assumptions, checked per step, per axis, on the flown data.)

With frame k's mode i_k (delay tau_k = delta_k + L) and inputs u_{k-1}, u_k (eq. 2):

- the model residual on the true state, w_k = x_{k+1} - (A x_k + B1(tau_k) u_{k-1} +
  B2(tau_k) u_k), must lie in W (sets.process_noise: the box [a T^2/2, a T] per axis);
- the residual on what the MPC sees, w_hat_k = x_hat_{k+1} - (A x_hat_k + B1 u_{k-1} + B2 u_k),
  must lie in W_hat(eps_{i_k}, eps_{i_{k+1}}) (eq. 9, sets.w_hat).

Membership in W_hat, a 2-D zonotope per axis: z is inside iff |n' z| <= h(n) for every facet
normal n, and a 2-D zonotope's facet normals are the perpendiculars of its generators.
"""
from __future__ import annotations

import msgspec
import numpy as np

from schemas.profile import Mode
from services.mpc.config import MpcConfig
from services.mpc.modesets import Design
from services.mpc.polytope import GeneratorSet
from services.mpc.sets import process_noise, w_hat

#: relative slack of a membership test (floating point, not tuning)
MEMBERSHIP_TOL = 1e-9


class DisturbanceFractions(msgspec.Struct, frozen=True, kw_only=True):
    """Over the steps k with x_{k+1} known: the share with the true residual outside W, and
    (over the steps with both estimates finite) with w_hat outside W_hat; the worst ratio of
    a residual to its set's extent along the violated facet (1 = on the boundary)."""

    steps: int
    residual_outside: float
    w_hat_outside: float
    residual_worst: float
    w_hat_worst: float


def zonotope_excess(g: GeneratorSet, z: np.ndarray) -> float:
    """max over facet normals n of |n' z| / h(n) for a 2-D generator set (<= 1: inside)."""
    cols = np.hstack([gen.m * gen.r[None, :] for gen in g.gens])
    cols = cols[:, np.linalg.norm(cols, axis=0) > 0.0]
    normals = np.stack([-cols[1], cols[0]], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    h = np.abs(normals @ cols).sum(axis=1)
    return float((np.abs(normals @ z) / h).max())


def residuals(x: np.ndarray, u: np.ndarray, modes: np.ndarray, design: Design) -> np.ndarray:
    """(K-1, 6): x_{k+1} - (A x_k + B1(tau_k) u_{k-1} + B2(tau_k) u_k), u_{-1} = u_0."""
    by_id = {d.mode_id: d.model for d in design.modes}
    u_prev = np.vstack([u[:1], u[:-1]])
    out = np.empty((len(x) - 1, 6))
    for k in range(len(x) - 1):
        m = by_id[int(modes[k])]
        out[k] = x[k + 1] - (m.a @ x[k] + m.b1 @ u_prev[k] + m.b2 @ u[k])
    return out


def fractions(x_true: np.ndarray, x_hat: np.ndarray, u: np.ndarray, modes: np.ndarray,
              design: Design, config: MpcConfig, profile_modes: list[Mode]) -> DisturbanceFractions:
    """The module doc's two checks over a flight's log (FlightLog arrays, frames in order)."""
    by_id = {m.id: m for m in profile_modes}
    axes = {d.mode_id: d.axes for d in design.modes}
    w_box = process_noise(config, design.period_s).gens[0].r           # (p, v) half-widths
    res = residuals(x_true, u, modes, design)
    ratio = np.abs(np.stack([res[:, [a, 3 + a]] for a in range(3)], axis=1)) / w_box   # (K-1, 3, 2)
    res_worst = ratio.max(axis=(1, 2))
    res_hat = residuals(x_hat, u, modes, design)
    sets: dict[tuple[int, int], list[GeneratorSet]] = {}    # W_hat per (mode_k, mode_k+1), per axis
    hat_worst = []
    for k, w in enumerate(res_hat):
        if not np.isfinite(w).all():
            continue
        pair = (int(modes[k]), int(modes[k + 1]))
        if pair not in sets:
            mk, mn = by_id[pair[0]], by_id[pair[1]]
            sets[pair] = [w_hat(config, axes[mk.id][a], mk, mn, a, design.period_s) for a in range(3)]
        hat_worst.append(max(zonotope_excess(sets[pair][a], w[[a, 3 + a]]) for a in range(3)))
    hw = np.asarray(hat_worst)
    lim = 1.0 + MEMBERSHIP_TOL
    return DisturbanceFractions(
        steps=len(res), residual_outside=float(np.mean(res_worst > lim)) if len(res) else 0.0,
        w_hat_outside=float(np.mean(hw > lim)) if hw.size else 0.0,
        residual_worst=float(res_worst.max()) if len(res) else 0.0,
        w_hat_worst=float(hw.max()) if hw.size else 0.0)
