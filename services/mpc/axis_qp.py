"""Eq. (12) condensed per world axis: the QP of one (current mode i, horizon mode j) pair
splits exactly into three QPs, one per axis a (the model, Q, R and every set are per axis).

Per axis, s_k = (p_k, v_k) of axis a and w_k the input that drives it (AXIS_INPUT[a]):

  s_1     = s1 + b2_i w_0,  s1 = A s_0 + b1_i w_{-1}                              (12c, 12e)
  s_{k+1} = A s_k + b1_j w_{k-1} + b2_j w_k, k = 1..N                             (12b)

so s_{1..N+1} = T s1 + G w with w = (w_0..w_N) (N+1 variables). With e = T_c s1 - r
(rows k = 1..N, the costed states) and Qb = blockdiag(Q_a):

  J_a = 0.5 w' H w + f' w + e' Qb e,  H = 2 (G_c' Qb G_c + R_a I),  f = F e,  F = 2 G_c' Qb
  lo_k <= s_k <= hi_k and lo_k^u <= w_{k-1} <= hi_k^u, k = 1..N                   (12f)
  H_f [s_{N+1}; w_N] <= h_f                                                       (12g)

As a solver sees it: simple bounds on w (w_N unbounded), then rows C w within
[row_lo - C_s s1, row_hi - C_s s1] (C_s: the rows' dependence on s1).

With the tracking terminal set (terminal = "tracking", tracking_set.py) the artificial steady
state p_s is one more variable, last in w: (12g) reads H_f [s_{N+1}; w_N; p_s] <= h_f, and the
cost gains q_s (p_s - r_N,p)^2 (its linear and constant parts are added per step, by the caller).

With a terminal cost (the classical baseline's DARE solution P per axis, over z = (p, v, u)),
the cost gains (z_{N+1} - z_r)' P (z_{N+1} - z_r), z_{N+1} = M w + [T_{N+1} s1; 0] with
M = [G_{N+1}; e_N'] and z_r = (r_{N+1}, 0) (qp.terminal_reference: one step past r_N at its
velocity): H gains 2 M' P M here; the caller adds 2 M' P c and c' P c, c = [T_{N+1} s1; 0] - z_r.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.mpc.discretisation import DelayModel
from services.mpc.model import AXIS_INPUT
from services.mpc.modesets import Design

#: what "no bound" is for the dense solvers (DAQP_INF, OSQP_INFTY, PIQP_INF)
QP_INF = 1e30


@dataclass(frozen=True)
class AxisModel2:
    """One axis of a DelayModel: a (2x2), b1 (2,), b2 (2,) over s = (p, v)."""

    a: np.ndarray
    b1: np.ndarray
    b2: np.ndarray


def axis_of(model: DelayModel, axis: int) -> AxisModel2:
    """The (p, v) block of axis `axis`; raises if the model does not decouple by axis."""
    rows, col = [axis, 3 + axis], AXIS_INPUT[axis]
    off = model.a.copy()
    off[np.ix_(rows, rows)] = 0.0
    others = [c for c in range(3) if c != col]
    coupled = max(np.abs(off[rows]).max(), np.abs(off[:, rows]).max(),
                  np.abs(model.b1[np.ix_(rows, others)]).max(),
                  np.abs(model.b2[np.ix_(rows, others)]).max())
    if coupled > 1e-12:
        raise ValueError(f"axis {axis}: the model couples axes (|off-axis entry| {coupled})")
    a = model.a[np.ix_(rows, rows)]
    return AxisModel2(a, model.b1[rows, col].copy(), model.b2[rows, col].copy())


@dataclass
class AxisQpData:
    """The condensed QP of one axis of pair (i, j) (module doc). n = N + 1 variables (N + 2
    with the tracking set's p_s), m = 2N + n_terminal rows. lo/hi: (n + m,) simple bounds then
    rows, at s1 = 0; c_s: (n + m, 2), the bounds' shift per unit s1 (zero on the simple bounds).
    offset_weight: q_s of p_s (0 without it)."""

    h: np.ndarray         # (n, n)
    f_map: np.ndarray     # F (n, 2N)
    c: np.ndarray         # (m, n)
    c_s: np.ndarray       # (n + m, 2)
    lo: np.ndarray
    hi: np.ndarray
    t: np.ndarray         # T (2(N+1), 2)
    g: np.ndarray         # G (2(N+1), n)
    q_tiled: np.ndarray   # Qb's diagonal (2N,)
    offset_weight: float = 0.0
    term_m: np.ndarray | None = None      # M (3, n) of the terminal cost (None: no terminal cost)
    term_p: np.ndarray | None = None      # P (3, 3)


def prediction(first: AxisModel2, rest: AxisModel2, horizon: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """(T, G) with s_{1..N+1} = T s1 + G w (eq. 12b-c stacked)."""
    n = horizon + 1
    t = np.zeros((2 * n, 2))
    g = np.zeros((2 * n, n))
    t[0:2] = np.eye(2)
    g[0:2, 0] = first.b2
    for k in range(1, n):
        t[2 * k:2 * k + 2] = rest.a @ t[2 * k - 2:2 * k]
        g[2 * k:2 * k + 2] = rest.a @ g[2 * k - 2:2 * k]
        g[2 * k:2 * k + 2, k - 1] += rest.b1
        g[2 * k:2 * k + 2, k] += rest.b2
    return t, g


def build_axis_qp(design: Design, i: int, j: int, axis: int, q_diag: np.ndarray,
                  r_diag: np.ndarray, offset_weight: float = 0.0) -> AxisQpData:
    """The condensed QP of axis `axis` of pair (i, j); q_diag (6,), r_diag (3,) of Q and R;
    offset_weight: q_s [1/m^2], used when the pair's terminal set has p_s (4 columns)."""
    n_h = design.horizon
    sets = design.pairs[(i, j)]
    zf = sets.terminal[axis]
    tracking = zf.H.shape[1] == 4
    n = n_h + 1 + tracking
    first = axis_of(design.modes[i].model, axis)
    rest = axis_of(design.modes[j].model, axis)
    t, g = prediction(first, rest, n_h)
    if tracking:
        g = np.hstack([g, np.zeros((g.shape[0], 1))])   # p_s moves no state
    qa = np.tile([q_diag[axis], q_diag[3 + axis]], n_h)
    g_c = g[:2 * n_h]
    r_diag_w = np.full(n, r_diag[AXIS_INPUT[axis]])
    if tracking:
        r_diag_w[-1] = offset_weight
    h = 2.0 * (g_c.T @ (qa[:, None] * g_c) + np.diag(r_diag_w))
    eye = np.eye(n)
    costs = design.modes[j].terminal_cost
    term_m = term_p = None
    if costs:
        term_m, term_p = np.vstack([g[2 * n_h:], eye[n_h]]), costs[axis]
        h = h + 2.0 * term_m.T @ term_p @ term_m
    term = zf.H[:, :2] @ g[2 * n_h:] + np.outer(zf.H[:, 2], eye[n_h])
    if tracking:
        term += np.outer(zf.H[:, 3], eye[n_h + 1])
    c = np.vstack([g_c, term])
    c_s = np.vstack([np.zeros((n, 2)), t[:2 * n_h], zf.H[:, :2] @ t[2 * n_h:]])
    box_lo, box_hi = sets.lo[1:, axis], sets.hi[1:, axis]   # (N, 3) over (p, v, u_{k-1})
    free = [-QP_INF] * (1 + tracking)
    lo = np.concatenate([box_lo[:, 2], free, box_lo[:, :2].ravel(), np.full(zf.h.size, -QP_INF)])
    hi = np.concatenate([box_hi[:, 2], [-f for f in free], box_hi[:, :2].ravel(), zf.h])
    return AxisQpData(0.5 * (h + h.T), 2.0 * g_c.T * qa[None, :], c, c_s, lo, hi, t, g, qa,
                      offset_weight if tracking else 0.0, term_m, term_p)
