"""Benchmark: one full RAMPC / SAMPC step (ContractController.step: reference, all modes of
the paper profile as QPs on OSQP with N = 15, selection, fallback, messages) along closed
loops on the spiral and the hourglass, against the same step formulated with cvxpy
(CLARABEL), measured side by side.

p99 on a shared 2-core machine depends on what else runs, so every trajectory is flown
ROUNDS times (interleaved controllers): the table gives every round's p50/p99 and the best
round (lowest p99). The split: p99 of the per-mode OSQP solve time (OSQP's own run_time)
and of the step's remainder (Python: reference, updates, selection, messages).

Run: .venv/bin/python -m tests.bench.bench_mpc
"""
from __future__ import annotations

import time

import msgspec
import numpy as np

from schemas.profile import load_profile
from services.mpc.baselines import mode_index
from services.mpc.config import MpcConfig, load_mpc_config
from services.mpc.controller import DESIGN_KIND, ContractController, load_design
from services.mpc.reference import MinJerkTrajectory, hourglass, spiral
from tests.bench.machine import describe
from tests.mpc.test_qp_cvxpy import cvxpy_qp

ROUNDS, STEPS, CVX_STEPS = 5, 340, 8
PERIOD_NS = 50_000_000


class Round(msgspec.Struct):
    """Times of one closed-loop flight [ms]: step (STEPS,), solve (STEPS, modes)."""

    step_ms: np.ndarray
    solve_ms: np.ndarray

    @property
    def p50(self) -> float:
        return float(np.percentile(self.step_ms, 50))

    @property
    def p99(self) -> float:
        return float(np.percentile(self.step_ms, 99))


def fly(ctl: ContractController, traj: MinJerkTrajectory, steps: int) -> Round:
    """Closed loop on the nominal model of the current mode; times every step."""
    ctl.start_ns, ctl.plan, ctl.selector.last_i = None, None, None
    x, u_prev, mode = np.r_[traj.sample(0.0)[:3], 0, 0, 0], np.zeros(3), 3
    step, solve = [], []
    for k in range(steps):
        t0 = time.perf_counter()
        out = ctl.step(x, k * PERIOD_NS, k, mode, u_prev)
        step.append(time.perf_counter() - t0)
        solve.append(out.status.solve_time_s)
        assert out.u is not None, f"step {k}: no input ({out.status.flags})"
        m = ctl.design.modes[mode_index(ctl.design, mode)].model
        x = m.a @ x + m.b1 @ u_prev + m.b2 @ out.u
        u_prev, mode = out.u, out.contract.mode_id
    return Round(np.array(step) * 1e3, np.array(solve) * 1e3)


def cvxpy_ms(ctl: ContractController, config: MpcConfig, steps: int) -> np.ndarray:
    """The same step as one cvxpy problem per mode, built per step as a cvxpy user would."""
    traj, design = spiral(), ctl.design
    x = np.r_[traj.sample(0.0)[:3], 0, 0, 0]
    out = []
    for k in range(steps):
        ref = traj.horizon(k * 0.05, design.horizon, 0.05)
        t0 = time.perf_counter()
        for j in range(len(design.modes)):
            cvxpy_qp(design, 3, j, config, x, np.zeros(3), ref)
        out.append(time.perf_counter() - t0)
    return np.array(out) * 1e3


def split(rounds: list[Round]) -> tuple[float, float, float]:
    """Over all rounds: p99 of the per-mode solve time, p50 and p99 of the step's
    non-solve part."""
    solve = np.concatenate([r.solve_ms.ravel() for r in rounds])
    rest = np.concatenate([r.step_ms - r.solve_ms.sum(axis=1) for r in rounds])
    return (float(np.percentile(solve, 99)), float(np.percentile(rest, 50)),
            float(np.percentile(rest, 99)))


def main() -> None:
    profile = load_profile("deploy/profiles/paper-odroid-svo.toml")
    config = load_mpc_config("deploy/mpc.toml")
    trajs = {"spiral": spiral(), "hourglass": hourglass()}
    ctls = {}
    for name, kind in (("RAMPC", "rampc"), ("SAMPC", "sampc")):
        cfg = msgspec.structs.replace(config, controller=kind)
        ctls[name] = (ContractController(cfg, profile, trajectory=trajs["spiral"],
                                         design=load_design(profile, cfg, DESIGN_KIND[kind])), cfg)
    rounds: dict[tuple[str, str], list[Round]] = {key: [] for key in
                                                   ((c, t) for c in ctls for t in trajs)}
    for _ in range(ROUNDS):
        for (c, t), lst in rounds.items():
            ctl = ctls[c][0]
            ctl.trajectory = trajs[t]
            lst.append(fly(ctl, trajs[t], STEPS))
    cvx = {c: float(np.median(cvxpy_ms(ctl, cfg, CVX_STEPS))) for c, (ctl, cfg) in ctls.items()}
    print(report(profile, config, rounds, cvx))


def report(profile, config, rounds, cvx) -> str:
    out = ["## MPC", "", f"Machine: {describe()}", "",
           f"One full step = ContractController.step: {len(profile.usable_modes())} QPs (one "
           f"per mode), N = {config.horizon_steps}, plus reference, selection and messages; "
           f"closed loop, {STEPS} steps per flight, {ROUNDS} rounds per trajectory (rounds "
           f"interleaved). cvxpy: {CVX_STEPS} steps on the spiral, CLARABEL, the same QPs built "
           f"per step as a cvxpy user would. Speed-up = cvxpy p50 / best round's p50.", "",
           "| controller | trajectory | best p50 (ms) | best p99 (ms) | p50 / p99 per round "
           "(ms) | solve p99 per mode (ms) | non-solve p50 / p99 (ms) | cvxpy p50 (ms) | "
           "speed-up (x) |", "|---|---|---|---|---|---|---|---|---|"]
    for (c, t), lst in rounds.items():
        best = min(lst, key=lambda r: r.p99)
        per = ", ".join(f"{r.p50:.2f}/{r.p99:.2f}" for r in lst)
        s99, o50, o99 = split(lst)
        out.append(f"| {c} | {t} | {best.p50:.3f} | {best.p99:.3f} | {per} | {s99:.3f} | "
                   f"{o50:.3f} / {o99:.3f} | {cvx[c]:.0f} | {cvx[c] / best.p50:.0f} |")
    out += ["", "Targets: p50 <= 1 ms, p99 <= 2 ms, >= 20x faster than cvxpy (best round; "
            "the per-round figures show how much the other jobs on the machine move p99)."]
    return "\n".join(out)


if __name__ == "__main__":
    main()
