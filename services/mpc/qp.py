"""The QP of eq. (12) for one (current mode i, horizon mode j) pair, on OSQP.

Decision vector y = [u_0 .. u_N, x_1 .. x_{N+1}] (3 (N+1) + 6 (N+1)), sparse form:

  min  sum_{j=1}^{N} (x_j - r_j)' Q (x_j - r_j) + sum_{j=0}^{N} u_j' R u_j      (12a)
  s.t. x_1 = A x_hat + B1(delta_i) u_{-1} + B2(delta_i) u_0                   (12b, 12c, 12e)
       x_{j+1} = A x_j + B1(delta) u_{j-1} + B2(delta) u_j, j = 1..N          (12b)
       (x_j, u_{j-1}) in Z_j(eps_i, eps), j = 1..N                          (12f)
       (x_{N+1}, u_N) in Z_f(eps_i, eps)                                     (12g)

With the tracking terminal set (tracking_set.py) y ends with the artificial steady state
p_s (3, one per axis): (12g) reads (x_{N+1}, u_N, p_s) in the pair's set per axis, and the cost
gains q_s |p_s - r_N,p|^2.

The (x_0 - r_0)' Q (x_0 - r_0) term is a constant added to the cost. The problem is set up
once; each step changes only q (reference) and the first equality rows' bounds (x_hat,
u_{-1}), warm-started from the previous solution (of the same horizon mode j: when the
current mode i changes, from the previous step's (i_prev, j) solution).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from services.mpc.config import MpcConfig
from services.mpc.model import AXIS_INPUT
from services.mpc.modesets import Design

if TYPE_CHECKING:
    import scipy.sparse as sp

INF = 1e20


@dataclass
class QpResult:
    """ok: solved (to tolerance); cost: J* without the alpha * power term; u: (N+1, 3);
    x: (N+1, 6) = x_1..x_{N+1}; solve_time_s: OSQP's own run time [s]; status: text."""

    ok: bool
    cost: float
    u: np.ndarray
    x: np.ndarray
    solve_time_s: float
    status: str


def cost_matrices(config: MpcConfig) -> tuple[np.ndarray, np.ndarray]:
    """Q (6x6) and R (3x3), diagonal."""
    c = config.cost
    return np.diag(np.r_[c.q_pos, c.q_vel]), np.diag(c.r_input)


@dataclass
class QpData:
    """The matrices of one pair's QP (also used to build the cvxpy twin in tests)."""

    P: sp.csc_matrix
    A: sp.csc_matrix
    lower: np.ndarray   # OSQP l: lower <= A y <= upper
    upper: np.ndarray   # OSQP u
    n_eq: int
    horizon: int
    a: np.ndarray
    b1_first: np.ndarray
    q_mat: np.ndarray
    offset_weight: float = 0.0   # q_s of the tracking set's p_s (0: no p_s)
    period_s: float = 0.0        # T [s] (the terminal cost's reference one step past r_N)
    #: the terminal cost per axis: (y columns of x_{N+1} p, v and u_N; P (3, 3); axis)
    terminal_cost: list[tuple[list[int], np.ndarray, int]] = field(default_factory=list)


def build_qp_data(design: Design, i: int, j: int, config: MpcConfig) -> QpData:
    import scipy.sparse as sp  # the reference path only (the default DAQP path needs no scipy)
    n = design.horizon
    mi, mj = design.modes[i].model, design.modes[j].model
    sets = design.pairs[(i, j)]
    n_s = 3 if sets.terminal[0].H.shape[1] == 4 else 0     # p_s per axis (tracking set)
    nu, nx = 3 * (n + 1), 6 * (n + 1) + n_s
    ui = lambda k: slice(3 * k, 3 * k + 3)                      # noqa: E731
    xi = lambda k: slice(nu + 6 * (k - 1), nu + 6 * k)          # x_k, k = 1..N+1  # noqa: E731
    eq = sp.lil_matrix((6 * (n + 1), nu + nx))
    eq[0:6, ui(0)] = -mi.b2
    eq[0:6, xi(1)] = np.eye(6)
    for k in range(1, n + 1):
        rows = slice(6 * k, 6 * k + 6)
        eq[rows, xi(k + 1)] = np.eye(6)
        eq[rows, xi(k)] = -mj.a
        eq[rows, ui(k - 1)] = -mj.b1
        eq[rows, ui(k)] = -mj.b2
    box_rows, box_lo, box_hi = [], [], []
    for k in range(1, n + 1):
        for axis in range(3):
            for comp, col in ((0, nu + 6 * (k - 1) + axis), (1, nu + 6 * (k - 1) + 3 + axis),
                              (2, 3 * (k - 1) + AXIS_INPUT[axis])):
                box_rows.append(col)
                box_lo.append(sets.lo[k, axis, comp])
                box_hi.append(sets.hi[k, axis, comp])
    box = sp.csr_matrix((np.ones(len(box_rows)), (np.arange(len(box_rows)), box_rows)),
                        shape=(len(box_rows), nu + nx))
    term_blocks, term_hi, term_cost = [], [], []
    for axis, zf in enumerate(sets.terminal):
        cols = [nu + 6 * n + axis, nu + 6 * n + 3 + axis, 3 * n + AXIS_INPUT[axis]]
        if design.modes[j].terminal_cost:
            term_cost.append((list(cols), design.modes[j].terminal_cost[axis], axis))
        if n_s:
            cols.append(nu + 6 * (n + 1) + axis)
        blk = sp.lil_matrix((zf.h.size, nu + nx))
        blk[:, cols] = zf.H
        term_blocks.append(blk.tocsr())
        term_hi.append(zf.h)
    a_mat = sp.vstack([eq.tocsr(), box] + term_blocks, format="csc")
    q_mat, r_mat = cost_matrices(config)
    p_diag = [2.0 * r_mat] * (n + 1) + [2.0 * q_mat] * n + [np.zeros((6, 6))]
    if n_s:
        p_diag.append(2.0 * config.tracking.offset_weight_per_m2 * np.eye(3))
    p_full = sp.block_diag(p_diag, format="csc")
    for cols, p3, _axis in term_cost:   # (z_{N+1} - z_r)' P (z_{N+1} - z_r) over (x_{N+1} p, v; u_N)
        rr, cc = np.meshgrid(cols, cols, indexing="ij")
        p_full = p_full + sp.csc_matrix((2.0 * p3.ravel(), (rr.ravel(), cc.ravel())), shape=p_full.shape)
    p_mat = sp.triu(p_full, format="csc")
    t_hi = np.concatenate(term_hi)
    lo = np.concatenate([np.zeros(6 * (n + 1)), box_lo, -INF * np.ones(t_hi.size)])
    hi = np.concatenate([np.zeros(6 * (n + 1)), box_hi, t_hi])
    return QpData(p_mat, a_mat, lo, hi, 6 * (n + 1), n, mi.a, mi.b1, q_mat,
                  config.tracking.offset_weight_per_m2 if n_s else 0.0, design.period_s, term_cost)


def terminal_reference(ref: np.ndarray, period_s: float) -> np.ndarray:
    """(3, 2): per axis (p, v) of r_{N+1}, the reference one step past the horizon's last point
    r_N at its velocity (exact for a reference moving at constant velocity over that step)."""
    return np.stack([ref[-1, :3] + period_s * ref[-1, 3:], ref[-1, 3:]], axis=1)


def tracking_terms(ref: np.ndarray, q_diag: np.ndarray, n_u: int, n_y: int, offset_weight: float = 0.0,
                   terminal_cost: list[tuple[list[int], np.ndarray, int]] | None = None,
                   period_s: float = 0.0) -> tuple[np.ndarray, float]:
    """The reference's part of eq. (12a) for y = [u; x_1..x_{N+1}]: q (n_y,) with
    q[x_j] = -2 Q r_j, j = 1..N, and the constant sum_{j=1}^{N} r_j' Q r_j (Q diagonal).
    ref: (N+1, 6) r_0..r_N. Shared by every QP of a step (Q does not depend on the mode).
    offset_weight q_s > 0: y ends with p_s (3), costed q_s |p_s - r_N,p|^2. terminal_cost
    (QpData.terminal_cost): -2 P z_r on its columns and z_r' P z_r, z_r = (r_{N+1}, 0) of
    terminal_reference with the frame period period_s [s]."""
    q = np.zeros(n_y)
    rq = ref[1:] * q_diag
    q[n_u:n_u + rq.size] = -2.0 * rq.ravel()
    const = float((rq * ref[1:]).sum())
    if offset_weight > 0.0:
        q[-3:] = -2.0 * offset_weight * ref[-1, :3]
        const += offset_weight * float(ref[-1, :3] @ ref[-1, :3])
    if terminal_cost:
        r_next = terminal_reference(ref, period_s)
        for cols, p3, axis in terminal_cost:
            z_r = np.r_[r_next[axis], 0.0]
            q[cols] += -2.0 * p3 @ z_r
            const += float(z_r @ p3 @ z_r)
    return q, const


class ModeQP:
    """One OSQP problem for the pair (i, j), set up once.

    The per-step calls go to the OSQP extension object directly when it is there (the
    Python wrapper's update() and solve() copy the vectors and rebuild an info namespace:
    ~15 us per QP, a third of the selector's Python overhead); otherwise to the public API."""

    def __init__(self, design: Design, i: int, j: int, config: MpcConfig):
        self.data = build_qp_data(design, i, j, config)
        self.n = design.horizon
        self.n_u = 3 * (self.n + 1)
        self.n_y = self.data.P.shape[0]
        self.q_diag = np.diag(self.data.q_mat).copy()
        self._l = self.data.lower.copy()
        self._u = self.data.upper.copy()
        import osqp
        s = config.solver
        self.solver = osqp.OSQP()
        self.solver.setup(self.data.P, np.zeros(self.n_y), self.data.A, self._l,
                          self._u, verbose=False, eps_abs=s.eps_abs, eps_rel=s.eps_rel,
                          max_iter=s.max_iter, polishing=s.polish, warm_starting=True, rho=s.rho,
                          check_termination=s.check_termination, adaptive_rho=True,
                          adaptive_rho_interval=s.adaptive_rho_interval, scaling=s.scaling)
        ext = getattr(self.solver, "_solver", None)
        self._ext = ext if all(hasattr(ext, a) for a in ("update_data_vec", "solve", "info",
                                                        "solution")) else None
        self.last_x: np.ndarray | None = None   # primal / dual of the last solve (warm starts)
        self.last_y: np.ndarray | None = None
        self.last_iter = 0

    def first_state(self, x_hat: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """x_1's affine part A x_hat + B1(delta_i) u_{-1} (eq. 12c); the same for every j."""
        return self.data.a @ x_hat + self.data.b1_first @ u_prev

    def solve(self, x_hat: np.ndarray, u_prev: np.ndarray, ref: np.ndarray) -> QpResult:
        """ref: (N+1, 6) reference states r_0..r_N."""
        q, const = tracking_terms(ref, self.q_diag, self.n_u, self.n_y, self.data.offset_weight,
                                  self.data.terminal_cost, self.data.period_s)
        e0 = x_hat - ref[0]
        return self.solve_prepared(self.first_state(x_hat, u_prev), q,
                                   const + float(e0 * self.q_diag @ e0))

    def warm_start_from(self, other: ModeQP) -> None:
        """Start from another pair's last solution (same variables; the dual of rows the
        two share, zero on the terminal rows when their counts differ)."""
        if other.last_x is None or other.last_y is None:
            return
        y = other.last_y
        if y.size != self._l.size:
            shared = self.data.n_eq + 9 * self.n   # dynamics and box rows
            y = np.r_[y[:shared], np.zeros(self._l.size - shared)]
        (self._ext or self.solver).warm_start(other.last_x, y)

    def solve_prepared(self, first: np.ndarray, q: np.ndarray, const: float) -> QpResult:
        """Solve with x_1's affine part, the linear cost q and the constant cost given
        (first_state, tracking_terms); const includes (x_0 - r_0)' Q (x_0 - r_0)."""
        n = self.n
        self._l[:6] = first
        self._u[:6] = first
        if self._ext is not None:
            self._ext.update_data_vec(q=q, l=self._l, u=self._u)
            self._ext.solve()
            info, y_x = self._ext.info, self._ext.solution
        else:
            self.solver.update(q=q, l=self._l, u=self._u)
            res = self.solver.solve(raise_error=False)
            info, y_x = res.info, res
        x, y = y_x.x, y_x.y
        self.last_iter = info.iter
        ok = info.status_val in (1, 2) and x is not None and bool(np.isfinite(x).all())
        if not ok:
            self.last_x = self.last_y = None
            return QpResult(False, np.inf, np.zeros((n + 1, 3)), np.zeros((n + 1, 6)),
                            info.run_time, info.status)
        self.last_x, self.last_y = x, y
        nu = self.n_u
        return QpResult(True, float(info.obj_val) + const, x[:nu].reshape(n + 1, 3),
                        x[nu:nu + 6 * (n + 1)].reshape(n + 1, 6), info.run_time, info.status)
