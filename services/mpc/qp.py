"""The QP of eq. (12) for one (current mode i, horizon mode j) pair, on OSQP.

Decision vector y = [u_0 .. u_N, x_1 .. x_{N+1}] (3 (N+1) + 6 (N+1)), sparse form:

  min  sum_{j=1}^{N} (x_j - r_j)' Q (x_j - r_j) + sum_{j=0}^{N} u_j' R u_j      (12a)
  s.t. x_1 = A x_hat + B1(delta_i) u_{-1} + B2(delta_i) u_0                   (12b, 12c, 12e)
       x_{j+1} = A x_j + B1(delta) u_{j-1} + B2(delta) u_j, j = 1..N          (12b)
       (x_j, u_{j-1}) in Z_j(eps_i, eps), j = 1..N                          (12f)
       (x_{N+1}, u_N) in Z_f(eps_i, eps)                                     (12g)

The (x_0 - r_0)' Q (x_0 - r_0) term is a constant added to the cost. The problem is set up
once; each step changes only q (reference) and the first equality rows' bounds (x_hat,
u_{-1}), warm-started from the previous solution.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from services.mpc.config import MpcConfig
from services.mpc.model import AXIS_INPUT
from services.mpc.modesets import Design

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
    l: np.ndarray
    u: np.ndarray
    n_eq: int
    horizon: int
    a: np.ndarray
    b1_first: np.ndarray
    q_mat: np.ndarray


def build_qp_data(design: Design, i: int, j: int, config: MpcConfig) -> QpData:
    n = design.horizon
    mi, mj = design.modes[i].model, design.modes[j].model
    nu, nx = 3 * (n + 1), 6 * (n + 1)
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
    sets = design.pairs[(i, j)]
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
    term_blocks, term_hi = [], []
    for axis, zf in enumerate(sets.terminal):
        cols = [nu + 6 * n + axis, nu + 6 * n + 3 + axis, 3 * n + AXIS_INPUT[axis]]
        blk = sp.lil_matrix((zf.h.size, nu + nx))
        blk[:, cols] = zf.H
        term_blocks.append(blk.tocsr())
        term_hi.append(zf.h)
    a_mat = sp.vstack([eq.tocsr(), box] + term_blocks, format="csc")
    q_mat, r_mat = cost_matrices(config)
    p_diag = [2.0 * r_mat] * (n + 1) + [2.0 * q_mat] * n + [np.zeros((6, 6))]
    p_mat = sp.triu(sp.block_diag(p_diag, format="csc"), format="csc")
    t_hi = np.concatenate(term_hi)
    lo = np.concatenate([np.zeros(6 * (n + 1)), box_lo, -INF * np.ones(t_hi.size)])
    hi = np.concatenate([np.zeros(6 * (n + 1)), box_hi, t_hi])
    return QpData(p_mat, a_mat, lo, hi, 6 * (n + 1), n, mi.a, mi.b1, q_mat)


class ModeQP:
    """One OSQP problem for the pair (i, j), set up once."""

    def __init__(self, design: Design, i: int, j: int, config: MpcConfig):
        self.data = build_qp_data(design, i, j, config)
        self.n = design.horizon
        self._l = self.data.l.copy()
        self._u = self.data.u.copy()
        self._q = np.zeros(self.data.P.shape[0])
        s = config.solver
        self.solver = osqp.OSQP()
        self.solver.setup(self.data.P, self._q, self.data.A, self._l, self._u, verbose=False,
                          eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=s.max_iter,
                          polishing=s.polish, warm_starting=True, rho=s.rho,
                          check_termination=s.check_termination)

    def solve(self, x_hat: np.ndarray, u_prev: np.ndarray, ref: np.ndarray) -> QpResult:
        """ref: (N+1, 6) reference states r_0..r_N."""
        d, n = self.data, self.n
        first = d.a @ x_hat + d.b1_first @ u_prev
        self._l[:6] = first
        self._u[:6] = first
        nu = 3 * (n + 1)
        q = self._q
        q[nu:nu + 6 * n] = (-2.0 * (ref[1:] @ d.q_mat)).ravel()
        self.solver.update(q=q, l=self._l, u=self._u)
        res = self.solver.solve(raise_error=False)
        info = res.info
        ok = info.status_val in (1, 2)  # solved, solved inaccurate
        y = res.x
        if not ok or y is None or not np.all(np.isfinite(y)):
            return QpResult(False, np.inf, np.zeros((n + 1, 3)), np.zeros((n + 1, 6)),
                            info.run_time, info.status)
        e0 = x_hat - ref[0]
        const = float(e0 @ d.q_mat @ e0) + float(np.einsum("ij,jk,ik->", ref[1:], d.q_mat, ref[1:]))
        return QpResult(True, float(info.obj_val) + const, y[:nu].reshape(n + 1, 3),
                        y[nu:].reshape(n + 1, 6), info.run_time, info.status)
