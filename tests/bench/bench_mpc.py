"""Benchmark: one full RAMPC / SAMPC step (all modes of the paper profile, N = 15) on OSQP,
against the same step formulated with cvxpy (CLARABEL), measured side by side.

Run: .venv/bin/python -m tests.bench.bench_mpc
"""
from __future__ import annotations

import time

import msgspec
import numpy as np

from schemas.profile import load_profile
from services.mpc.config import load_mpc_config
from services.mpc.controller import load_design
from services.mpc.rampc import ModeSelector
from services.mpc.reference import spiral
from tests.mpc.test_qp_cvxpy import cvxpy_qp

STEPS, CVX_STEPS = 300, 8


def _closed_loop_times(selector: ModeSelector, design, steps: int) -> np.ndarray:
    traj = spiral()
    x, u_prev, i = np.r_[traj.sample(0.0)[:3], 0, 0, 0], np.zeros(3), 3
    out = []
    for k in range(steps):
        ref = traj.horizon(k * 0.05, design.horizon, 0.05)
        t0 = time.perf_counter()
        sel = selector.step(x, u_prev, i, ref)
        out.append(time.perf_counter() - t0)
        u = sel.results[sel.best].u[0]
        m = design.modes[i].model
        x = m.a @ x + m.b1 @ u_prev + m.b2 @ u
        u_prev, i = u, sel.best
    return np.array(out)


def _cvxpy_times(design, config, steps: int) -> np.ndarray:
    traj = spiral()
    x = np.r_[traj.sample(0.0)[:3], 0, 0, 0]
    out = []
    for k in range(steps):
        ref = traj.horizon(k * 0.05, design.horizon, 0.05)
        t0 = time.perf_counter()
        for j in range(len(design.modes)):
            cvxpy_qp(design, 3, j, config, x, np.zeros(3), ref)
        out.append(time.perf_counter() - t0)
    return np.array(out)


def main() -> None:
    profile = load_profile("deploy/profiles/paper-odroid-svo.toml")
    config = load_mpc_config("deploy/mpc.toml")
    rows = []
    for name, kind in (("RAMPC", "robust"), ("SAMPC", "stochastic")):
        cfg = msgspec.structs.replace(config, controller="rampc" if kind == "robust" else "sampc")
        design = load_design(profile, cfg, kind)
        osqp_t = _closed_loop_times(ModeSelector(design, cfg), design, STEPS) * 1e3
        cvx_t = _cvxpy_times(design, cfg, CVX_STEPS) * 1e3
        p50, p99 = np.percentile(osqp_t, [50, 99])
        rows.append((name, p50, p99, float(np.median(cvx_t)), float(np.median(cvx_t)) / p50))
    print("## MPC\n")
    print(f"One full step = {len(profile.usable_modes())} QPs (one per mode), N = "
          f"{config.horizon_steps}, closed loop on the spiral, {STEPS} steps (cvxpy: "
          f"{CVX_STEPS} steps, CLARABEL, same QPs built per step as a cvxpy user would).\n")
    print("| controller | OSQP p50 (ms) | OSQP p99 (ms) | cvxpy p50 (ms) | speed-up (x) |")
    print("|---|---|---|---|---|")
    for name, p50, p99, cvx, ratio in rows:
        print(f"| {name} | {p50:.3f} | {p99:.3f} | {cvx:.1f} | {ratio:.0f} |")
    print("\nTargets: p50 <= 1 ms, p99 <= 2 ms, >= 20x faster than cvxpy.")


if __name__ == "__main__":
    main()
