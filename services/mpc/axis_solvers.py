"""Solvers for the small dense QPs of axis_qp.py: min 0.5 w' H w + f' w subject to
lo[:n] <= w <= hi[:n] and lo[n:] <= C w <= hi[n:], set up once, then only f and the
bounds change per step (each keeps its own warm start: DAQP its active set, the others
their last primal/dual iterate).

- "daqp": DAQP, a dual active-set solver (exact up to its primal tolerance, 1e-6);
- "osqp_axis": OSQP (ADMM) on the same condensed QP, with the [solver] settings;
- "proxsuite": ProxQP dense (proximal augmented Lagrangian), box constraints native (on
  the spiral it calls ~3 % of these QPs primal infeasible that DAQP and OSQP solve);
- "piqp": PIQP dense (proximal interior point).

Only DAQP is a dependency of the project; the others are imported on use (tests/bench).
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

from services.mpc.config import SolverConfig


class SmallQP(Protocol):
    def solve(self, f: np.ndarray, lo: np.ndarray, hi: np.ndarray
              ) -> tuple[np.ndarray | None, float, float]:
        """(w or None when not solved, 0.5 w'Hw + f'w, the solver's own time [s])."""
        ...


class DaqpQP:
    """DAQP workspace (daqp.Model): update(f, bounds) + solve, warm from the last active set."""

    def __init__(self, h: np.ndarray, c: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 settings: SolverConfig):
        import daqp
        self.model = daqp.Model()
        flag, _ = self.model.setup(h, np.zeros(h.shape[0]), c, hi, lo)
        if flag < 0:
            raise ValueError(f"DAQP setup failed (exit flag {flag})")

    def solve(self, f, lo, hi):
        self.model.update(f=f, bupper=hi, blower=lo)
        x, fval, flag, info = self.model.solve()
        return (x if flag > 0 else None), fval, info["solve_time"]


class OsqpAxisQP:
    """OSQP on the condensed QP (A = [I; C]), the [solver] ADMM settings."""

    def __init__(self, h, c, lo, hi, settings: SolverConfig):
        import osqp
        import scipy.sparse as sp
        n = h.shape[0]
        self.solver = osqp.OSQP()
        self.solver.setup(sp.triu(sp.csc_matrix(h), format="csc"), np.zeros(n),
                          sp.vstack([sp.eye(n), sp.csc_matrix(c)], format="csc"), lo, hi,
                          verbose=False, eps_abs=settings.eps_abs, eps_rel=settings.eps_rel,
                          max_iter=settings.max_iter, polishing=settings.polish,
                          warm_starting=True, rho=settings.rho,
                          check_termination=settings.check_termination, adaptive_rho=True,
                          adaptive_rho_interval=settings.adaptive_rho_interval,
                          scaling=settings.scaling)

    def solve(self, f, lo, hi):
        self.solver.update(q=f, l=lo, u=hi)
        res = self.solver.solve(raise_error=False)
        ok = res.info.status_val in (1, 2) and res.x is not None
        return (res.x if ok else None), res.info.obj_val, res.info.run_time


class ProxsuiteQP:
    """ProxQP dense with native box constraints, warm from the previous result."""

    def __init__(self, h, c, lo, hi, settings: SolverConfig):
        import proxsuite
        n, m = h.shape[0], c.shape[0]
        self.n = n
        self.qp = proxsuite.proxqp.dense.QP(n, 0, m, True)
        self.qp.settings.eps_abs = 1e-6
        self.qp.settings.eps_rel = 0.0
        self.qp.settings.max_iter = 10000
        self.qp.settings.compute_timings = True
        lo, hi = np.clip(lo, -1e20, 1e20), np.clip(hi, -1e20, 1e20)
        self.qp.init(h, np.zeros(n), np.zeros((0, n)), np.zeros(0), c, lo[n:], hi[n:],
                     lo[:n], hi[:n])
        self.qp.solve()   # a previous result must exist before warm starting from it
        self.qp.settings.initial_guess = (
            proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT)
        self._solved = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED

    def solve(self, f, lo, hi):
        n = self.n
        lo, hi = np.clip(lo, -1e20, 1e20), np.clip(hi, -1e20, 1e20)
        self.qp.update(g=f, l=lo[n:], u=hi[n:], l_box=lo[:n], u_box=hi[:n])
        self.qp.solve()
        r = self.qp.results
        x = r.x.copy() if r.info.status == self._solved else None
        return x, r.info.objValue, r.info.solve_time * 1e-6


class PiqpQP:
    """PIQP dense (x_l <= w <= x_u, h_l <= C w <= h_u)."""

    def __init__(self, h, c, lo, hi, settings: SolverConfig):
        import piqp
        n = h.shape[0]
        self.n = n
        self.piqp = piqp
        self.solver = piqp.DenseSolver()
        self.solver.settings.eps_abs = 1e-6
        self.solver.settings.eps_rel = 1e-7
        self.solver.settings.compute_timings = True
        self.solver.setup(np.asfortranarray(h), np.zeros(n), None, None,
                          np.asfortranarray(c), lo[n:], hi[n:], lo[:n], hi[:n])

    def solve(self, f, lo, hi):
        n = self.n
        self.solver.update(c=f, h_l=lo[n:], h_u=hi[n:], x_l=lo[:n], x_u=hi[:n])
        status = self.solver.solve()
        r = self.solver.result
        x = r.x.copy() if status == self.piqp.PIQP_SOLVED else None
        return x, r.info.primal_obj, r.info.run_time


SOLVERS: dict[str, type] = {"daqp": DaqpQP, "osqp_axis": OsqpAxisQP,
                            "proxsuite": ProxsuiteQP, "piqp": PiqpQP}


def small_qp(name: str, h: np.ndarray, c: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             settings: SolverConfig) -> SmallQP:
    """The solver `name` (a key of SOLVERS) set up on one condensed QP."""
    return SOLVERS[name](h, c, lo, hi, settings)
