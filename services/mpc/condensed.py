"""All horizon modes of one step on the condensed per-axis QPs (axis_qp.py): for current
mode i, 3 axes x len(allowed) small QPs, one solver each (axis_solvers.py).

What is shared is computed once per step, for the three axes at once (block-diagonal
maps): x_1's affine part s1 (eq. 12c, the same for every j), e = T_c s1 - r (T depends
only on A, the same in every mode), every QP's linear cost F e in one product, every QP's
bound shift C_s s1 in another. The result per j is the full QP's QpResult (u (N+1, 3),
x = x_1..x_{N+1}, the eq. (12a) cost = sum over axes + (x_0 - r_0)' Q (x_0 - r_0)).
"""
from __future__ import annotations

import numpy as np

from services.mpc.axis_qp import AxisQpData, build_axis_qp
from services.mpc.axis_solvers import SmallQP, small_qp
from services.mpc.config import MpcConfig
from services.mpc.model import AXIS_INPUT
from services.mpc.modesets import Design
from services.mpc.qp import QpResult, cost_matrices, terminal_reference

#: u's column c is driven by axis INPUT_AXIS[c]
INPUT_AXIS = np.argsort(AXIS_INPUT)
#: s1 of the three axes, (p_a, v_a) per axis, from x_1 = [p (3), v (3)]
S1_INDEX = np.array([0, 3, 1, 4, 2, 5])


def block_diag(*blocks: np.ndarray) -> np.ndarray:
    """The block-diagonal matrix of 2-D blocks (scipy.linalg.block_diag without scipy)."""
    out = np.zeros((sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks)))
    r = c = 0
    for b in blocks:
        out[r:r + b.shape[0], c:c + b.shape[1]] = b
        r, c = r + b.shape[0], c + b.shape[1]
    return out


def reference_index(horizon: int) -> np.ndarray:
    """Indices into ref.ravel() ((N+1, 6) r_0..r_N) of e's reference part: per axis a,
    (p_a, v_a) of r_1..r_N."""
    k = np.arange(1, horizon + 1)[:, None] * 6
    return np.concatenate([(k + np.array([a, 3 + a])).ravel() for a in range(3)])


class ModeStack:
    """Current mode i: the QPs of every (axis, allowed j), in that order, and the maps."""

    def __init__(self, data: list[list[AxisQpData]], config: MpcConfig):
        flat = [d for per_axis in data for d in per_axis]     # (axis, j) order
        self.n = flat[0].h.shape[0]
        self.n_j = len(data[0])
        self.t = block_diag(*[per_axis[0].t for per_axis in data])
        n_s = data[0][0].t.shape[0]
        self.costed = np.concatenate([a * n_s + np.arange(n_s - 2) for a in range(3)])
        self.q_tiled = np.concatenate([per_axis[0].q_tiled for per_axis in data])
        self.f_map = block_diag(*[np.vstack([d.f_map for d in per_axis]) for per_axis in data])
        self.c_s = block_diag(*[np.vstack([d.c_s for d in per_axis]) for per_axis in data])
        self.lo = np.concatenate([d.lo for d in flat])
        self.hi = np.concatenate([d.hi for d in flat])
        ends = np.cumsum([d.lo.size for d in flat])
        self.bounds = [slice(int(e - d.lo.size), int(e)) for e, d in zip(ends, flat, strict=True)]
        self.costs = [slice(q * self.n, (q + 1) * self.n) for q in range(len(flat))]
        self.g = np.stack([d.g for d in flat])                # (3 n_j, 2(N+1), n)
        # the tracking set's p_s (last variable of each QP): its cost q_s (p_s - r_N,p)^2
        self.offset_w = np.array([d.offset_weight for d in flat])
        self.tracking = bool(self.offset_w.any())
        # a terminal cost: (QP index, 2 M'P (n, 3), P, axis) (the classical baseline's DARE P)
        self.terminal = [(q, 2.0 * d.term_m.T @ d.term_p, d.term_p, q // self.n_j) for q, d in enumerate(flat)
                         if d.term_m is not None and d.term_p is not None]
        self.solvers: list[SmallQP] = [small_qp(config.solver.backend, d.h, d.c, d.lo, d.hi,
                                                config.solver) for d in flat]


class CondensedModes:
    """solve(i, x_hat, u_prev, ref) -> one QpResult per allowed horizon mode."""

    def __init__(self, design: Design, config: MpcConfig, allowed: list[int]):
        q_mat, r_mat = cost_matrices(config)
        self.q_diag, r_diag = np.diag(q_mat).copy(), np.diag(r_mat).copy()
        self.allowed = allowed
        self.n = design.horizon + 1          # inputs u_0..u_N (the QPs may add p_s)
        self.ref_index = reference_index(design.horizon)
        q_s = config.tracking.offset_weight_per_m2
        self.stacks = [ModeStack([[build_axis_qp(design, i, j, a, self.q_diag, r_diag, q_s)
                                   for j in allowed] for a in range(3)], config)
                       for i in range(len(design.modes))]
        self.period_s = design.period_s
        self.a = [m.model.a for m in design.modes]
        self.b1 = [m.model.b1 for m in design.modes]

    def solve(self, i: int, x_hat: np.ndarray, u_prev: np.ndarray, ref: np.ndarray
              ) -> list[QpResult]:
        """ref: (N+1, 6) r_0..r_N. Eq. (12) for every allowed j from current mode i."""
        st, n, n_j = self.stacks[i], self.n, len(self.allowed)
        s1 = (self.a[i] @ x_hat + self.b1[i] @ u_prev)[S1_INDEX]
        ts = st.t @ s1
        e = ts[st.costed] - ref.ravel()[self.ref_index]
        e0 = x_hat - ref[0]
        const = float(e0 * self.q_diag @ e0) + float(e * st.q_tiled @ e)
        fs = st.f_map @ e
        if st.tracking:   # q_s (p_s - r_N,p)^2 per axis: -2 q_s r_N,p on p_s, q_s r^2 constant
            r_n = np.repeat(ref[-1, :3], n_j)
            fs[st.n - 1::st.n] -= 2.0 * st.offset_w * r_n
            const += float(st.offset_w[::n_j] @ ref[-1, :3] ** 2)
        const_q = np.zeros(3 * n_j)
        if st.terminal:   # (z_{N+1} - z_r)' P (z_{N+1} - z_r) of each QP q, z_r = (r_{N+1}, 0)
            r_next = terminal_reference(ref, self.period_s)
            for q, mp2, p, axis in st.terminal:
                c = np.r_[ts.reshape(3, n, 2)[axis, -1] - r_next[axis], 0.0]
                fs[st.costs[q]] += mp2 @ c
                const_q[q] = float(c @ p @ c)
        shift = st.c_s @ s1
        lo, hi = st.lo - shift, st.hi - shift
        w = np.zeros((3 * n_j, st.n))
        fval = np.zeros(3 * n_j)
        time_s = np.zeros(3 * n_j)
        ok = np.ones(3 * n_j, bool)
        for q, (solver, b, c) in enumerate(zip(st.solvers, st.bounds, st.costs, strict=True)):
            wq, fval[q], time_s[q] = solver.solve(fs[c], lo[b], hi[b])
            if wq is None:
                ok[q] = False
            else:
                w[q] = wq
        s = np.einsum("qrn,qn->qr", st.g, w).reshape(3, n_j, n, 2)
        s += ts.reshape(3, 1, n, 2)
        u = w[:, :n].reshape(3, n_j, n).transpose(1, 2, 0)[:, :, INPUT_AXIS]
        x = s.transpose(1, 2, 3, 0).reshape(n_j, n, 6)
        cost = (fval + const_q).reshape(3, n_j).sum(axis=0) + const
        ok_j = np.all(ok.reshape(3, n_j), axis=0).tolist()
        t_j = time_s.reshape(3, n_j).sum(axis=0)
        return [QpResult(True, float(cost[jj]), u[jj], x[jj], float(t_j[jj]), "solved")
                if ok_j[jj] else QpResult(False, np.inf, np.zeros((n, 3)), np.zeros((n, 6)),
                                          float(t_j[jj]), "not solved")
                for jj in range(n_j)]
