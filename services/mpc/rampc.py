"""Algorithm 1 of the report (RAMPC): solve the QP of eq. (12) for every allowed horizon
mode (delta, eps) given the current mode (delta_k, eps_k), add alpha * (N+1) * power [W]
(eq. 4) and any per-mode extra cost, and take the argmin: u_k and the contract for k+1.

The same selector runs SAMPC (a stochastic design), the fixed-mode baselines (one
allowed mode) and the error-aware variant (extra per-mode costs).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.mpc.condensed import CondensedModes
from services.mpc.config import MpcConfig
from services.mpc.model import AXIS_INPUT
from services.mpc.modesets import Design
from services.mpc.qp import ModeQP, QpResult, tracking_terms

#: [x_hat (6), u_prev (3)] -> Z_0's (axis, (p, v, u)) order: u of axis a is AXIS_INPUT[a]
Z0_INDEX = np.array([[a, 3 + a, 6 + AXIS_INPUT[a]] for a in range(3)]).ravel()


@dataclass
class Selection:
    """Result of one step: best horizon-mode index (or -1), per-mode totals and results."""

    best: int
    totals: np.ndarray
    results: list[QpResult | None]


class ModeSelector:
    """Algorithm 1 over a Design. allowed: indices of horizon modes considered.

    extra_cost: per-mode constant added to J* (zeros for RAMPC)."""

    def __init__(self, design: Design, config: MpcConfig, allowed: list[int] | None = None,
                 alpha: float | None = None, extra_cost: np.ndarray | None = None):
        self.design = design
        n_modes = len(design.modes)
        self.allowed = list(range(n_modes)) if allowed is None else list(allowed)
        self.alpha = config.cost.alpha if alpha is None else alpha
        self.extra = np.zeros(n_modes) if extra_cost is None else np.asarray(extra_cost, float)
        self.power_w = np.array([m.power_w for m in design.modes])
        self.condensed = (CondensedModes(design, config, self.allowed)
                          if config.solver.backend != "osqp" else None)
        self.qps = {} if self.condensed else {(i, j): ModeQP(design, i, j, config)
                                              for i in range(n_modes) for j in self.allowed}
        self.last_i: int | None = None
        self._n1 = design.horizon + 1
        self._fixed = self.alpha * self._n1 * self.power_w + self.extra  # eq. (4) + extra

    def in_z0(self, x_hat: np.ndarray, u_prev: np.ndarray, i: int, tol: float = 1e-3) -> bool:
        """(x_hat, u_{-1}) in Z_0(eps_i) (eq. 13a), up to the solver tolerance scale."""
        ps = self.design.pairs[(i, self.allowed[0])]
        z = np.concatenate((x_hat, u_prev))[Z0_INDEX]      # (axis, comp) order, raveled
        return bool((z >= ps.lo[0].ravel() - tol).all() and (z <= ps.hi[0].ravel() + tol).all())

    def step(self, x_hat: np.ndarray, u_prev: np.ndarray, i: int, ref: np.ndarray) -> Selection:
        """Solve every allowed mode from current mode index i; ref (N+1, 6).

        The reference terms and x_1's affine part are the same for every horizon mode, so
        they are computed once; when i changed, each (i, j) QP starts from the previous
        step's (i_prev, j) solution instead of its own (older) one."""
        n_modes = len(self.design.modes)
        totals = np.full(n_modes, np.inf)
        results: list[QpResult | None] = [None] * n_modes
        if self.condensed is not None:
            for j, res in zip(self.allowed, self.condensed.solve(i, x_hat, u_prev, ref),
                              strict=True):
                results[j] = res
                totals[j] = res.cost + self._fixed[j] if res.ok else np.inf
        else:
            self._solve_osqp(x_hat, u_prev, i, ref, results, totals)
        self.last_i = i
        best = int(np.argmin(totals)) if np.isfinite(totals).any() else -1
        return Selection(best, totals, results)

    def _solve_osqp(self, x_hat: np.ndarray, u_prev: np.ndarray, i: int, ref: np.ndarray,
                    results: list[QpResult | None], totals: np.ndarray) -> None:
        """The reference path: one full sparse OSQP problem per horizon mode."""
        first_qp = self.qps[(i, self.allowed[0])]
        q, const = tracking_terms(ref, first_qp.q_diag, first_qp.n_u, first_qp.n_y,
                                  first_qp.data.offset_weight, first_qp.data.terminal_cost,
                                  first_qp.data.period_s)
        e0 = x_hat - ref[0]
        const += float(e0 * first_qp.q_diag @ e0)
        first = first_qp.first_state(x_hat, u_prev)
        switched_from = self.last_i if self.last_i != i else None
        for j in self.allowed:
            qp = self.qps[(i, j)]
            if switched_from is not None:
                qp.warm_start_from(self.qps[(switched_from, j)])
            res = qp.solve_prepared(first, q, const)
            results[j] = res
            if res.ok:
                totals[j] = res.cost + self._fixed[j]

