"""Benchmark: one full RAMPC / SAMPC step (ContractController.step: reference, every mode of
the paper profile as QPs with N = 15, selection, fallback, messages) along closed loops on
the spiral and the hourglass, on every QP path side by side in one run, against the same
step formulated with cvxpy (CLARABEL).

Paths (MpcConfig.solver.backend): "osqp" = the full sparse QP per mode on OSQP (the
reference path, deploy settings), "daqp" / "osqp_axis" / "proxsuite" / "piqp" = the QP
condensed per axis (12 QPs of 16 variables per step, services/mpc/axis_qp.py). Exactness:
every path replays the states of an exact reference flight (OSQP, eps 1e-8, polished) and
gives max |u_0 - u_0,ref| and how many steps chose the same mode.

p99 on a shared 2-core machine depends on what else runs, so every (path, controller,
trajectory) is flown ROUNDS times, rounds interleaved: the table gives every round's
p50/p99 and the best round (lowest p99). The split: p99 of the per-mode solve time (the
solver's own time, summed over the 3 axes on the condensed paths) and of the step's
remainder (Python: reference, condensing, updates, selection, messages).

Run: .venv/bin/python -m tests.bench.bench_mpc
"""
from __future__ import annotations

import importlib.util
import time

import msgspec
import numpy as np

from schemas.profile import load_profile
from services.mpc.config import MpcConfig, load_mpc_config
from services.mpc.controller import DESIGN_KIND, ContractController, load_design
from services.mpc.reference import MinJerkTrajectory, hourglass, spiral
from tests.bench.machine import describe
from tests.mpc.flights import exact_reference, fly_closed_loop, replay
from tests.mpc.test_qp_cvxpy import cvxpy_qp

ROUNDS, STEPS, CVX_STEPS = 5, 340, 8
PATHS = ("daqp", "osqp", "osqp_axis", "proxsuite", "piqp")
#: the solver module each path needs (the optional ones are skipped when not installed)
MODULE = {"daqp": "daqp", "osqp": "osqp", "osqp_axis": "osqp", "proxsuite": "proxsuite",
          "piqp": "piqp"}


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
    step, solve = [], []

    def timed(x, t_ns, k, mode, u_prev):
        t0 = time.perf_counter()
        out = ctl.step(x, t_ns, k, mode, u_prev)
        step.append(time.perf_counter() - t0)
        solve.append(out.status.solve_time_s)
        return out
    fly_closed_loop(ctl, traj, steps, timed)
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


def with_backend(config: MpcConfig, backend: str) -> MpcConfig:
    return msgspec.structs.replace(config, solver=msgspec.structs.replace(config.solver,
                                                                          backend=backend))


def main() -> None:
    profile = load_profile("deploy/profiles/paper-odroid-svo.toml")
    config = load_mpc_config("deploy/mpc.toml")
    trajs = {"spiral": spiral(), "hourglass": hourglass()}
    paths = [p for p in PATHS if importlib.util.find_spec(MODULE[p]) is not None]
    ctls: dict[tuple[str, str], tuple[ContractController, MpcConfig]] = {}
    exact: dict[tuple[str, str, str], tuple[float, int, int]] = {}
    for name, kind in (("RAMPC", "rampc"), ("SAMPC", "sampc")):
        cfg = msgspec.structs.replace(config, controller=kind)
        design = load_design(profile, cfg, DESIGN_KIND[kind])
        refs = {t: exact_reference(cfg, profile, design, tr, STEPS) for t, tr in trajs.items()}
        for p in paths:
            ctl = ContractController(with_backend(cfg, p), profile, trajectory=trajs["spiral"],
                                     design=design)
            ctls[(p, name)] = (ctl, cfg)
            for t, tr in trajs.items():
                ctl.trajectory = tr
                exact[(p, name, t)] = replay(ctl, refs[t])
    rounds: dict[tuple[str, str, str], list[Round]] = {(p, c, t): [] for (p, c) in ctls
                                                       for t in trajs}
    for _ in range(ROUNDS):
        for (p, c, t), lst in rounds.items():
            ctl = ctls[(p, c)][0]
            ctl.trajectory = trajs[t]
            lst.append(fly(ctl, trajs[t], STEPS))
    cvx = {c: float(np.median(cvxpy_ms(ctl, cfg, CVX_STEPS)))
           for (p, c), (ctl, cfg) in ctls.items() if p == paths[0]}
    print(report(profile, config, rounds, exact, cvx))


def report(profile, config, rounds, exact, cvx) -> str:
    out = ["## MPC", "", f"Machine: {describe()}", "",
           f"One full step = ContractController.step: {len(profile.usable_modes())} modes, "
           f"N = {config.horizon_steps}, plus reference, selection and messages; closed loop, "
           f"{STEPS} steps per flight, {ROUNDS} rounds per (path, controller, trajectory), "
           "rounds interleaved. Paths: `osqp` = the full sparse QP per mode on OSQP (the "
           "reference path, eps 1e-4); the others = the QP condensed per axis, 12 QPs of 16 "
           "variables per step. Exactness: each path replays the states of an exact flight "
           "(OSQP eps 1e-8, polished): max |u_0 - u_0,exact| and steps with the same mode. "
           f"cvxpy: {CVX_STEPS} steps on the spiral, CLARABEL, the same QPs built per step as "
           "a cvxpy user would. Speed-up = cvxpy p50 / best round's p50.", "",
           "| path | controller | trajectory | best p50 (ms) | best p99 (ms) | p50 / p99 per "
           "round (ms) | solve p99 per mode (ms) | non-solve p50 / p99 (ms) | max abs du_0 | "
           "same mode | speed-up vs cvxpy (x) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for (p, c, t), lst in rounds.items():
        best = min(lst, key=lambda r: r.p99)
        per = ", ".join(f"{r.p50:.2f}/{r.p99:.2f}" for r in lst)
        s99, o50, o99 = split(lst)
        du, same, n = exact[(p, c, t)]
        out.append(f"| {p} | {c} | {t} | {best.p50:.3f} | {best.p99:.3f} | {per} | {s99:.3f} "
                   f"| {o50:.3f} / {o99:.3f} | {du:.1e} | {same}/{n} | "
                   f"{cvx[c] / best.p50:.0f} |")
    out += ["", "cvxpy p50 per step: " + ", ".join(f"{c} {v:.0f} ms" for c, v in cvx.items())
            + ".", "", "Targets (the default path, daqp): p50 <= 0.25 ms, p99 <= 0.6 ms (best "
            "round; the per-round figures show how much the other jobs on the machine move "
            "p99); u_0 within 1e-4 of the exact solution, the same mode on every step."]
    return "\n".join(out)


if __name__ == "__main__":
    main()
