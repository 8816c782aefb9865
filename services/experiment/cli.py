"""`contractflight experiment`: the report's Section VIII in SITL (DESIGN.md §7).

Flies every setting of the grid (both baselines at each fixed mode; RAMPC, SAMPC and the
error-aware selection at each alpha) on each trajectory and seed, in lockstep, and
writes the report: REPORT.md with the J_true / energy / mode-fraction tables, a JSON of
every flight's score, and PNG plots (J_true vs energy per trajectory; one flight's
tracking, mode and cost over time).

`contractflight experiment sensitivity`: the sensitivity study (sensitivity.py): the
verdict over reference speed (--time-scales) x flight volume (--volume-scales).

`contractflight experiment compare BASE OTHER`: two grids' scores setting by setting,
paired by seed (compare.py).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import msgspec

from services.experiment import sensitivity_report
from services.experiment.config import STACK_FOR_ESTIMATOR, FlightConfig, Setting, default_grid
from services.experiment.flight import quiet_nodes, stack_profile
from services.experiment.metrics import FlightScore
from services.experiment.parallel import Job, run_jobs
from services.experiment.report import aggregate, markdown_table, plot_performance
from services.experiment.sensitivity import ALPHAS, SensitivityRun, run_study, study_settings


def grid_jobs(settings: list[Setting], trajectories: list[str], seeds: list[int], out: Path,
              base: FlightConfig) -> list[Job]:
    """Every (trajectory, setting, seed) flight, in the scores file's order; the first seed
    of RAMPC and SAMPC at alpha = 0.001 also writes its tracking plot."""
    jobs = []
    for traj in trajectories:
        for setting in settings:
            for seed in seeds:
                cfg = msgspec.structs.replace(base, trajectory=traj, seed=seed)
                plot = (seed == seeds[0] and setting.controller in ("rampc", "sampc")
                        and setting.alpha == 0.001)
                jobs.append(Job(setting, cfg, str(out / f"flight-{Path(traj).stem}-{setting.controller}.png")
                                if plot else "", f"{setting.label}, {Path(traj).stem}"))
    return jobs


def run_grid(settings: list[Setting], trajectories: list[str], seeds: list[int], out: Path,
             base: FlightConfig, workers: int = 0, cluster: str = "", quiet: bool = False) -> list:
    """Fly the grid (parallel.run_jobs: local processes, or a Dask cluster); scores in grid order."""
    out.mkdir(parents=True, exist_ok=True)

    partial = (out / "scores-partial.jsonl").open("wb")

    def line(job: Job, score) -> None:
        partial.write(msgspec.json.encode(score) + b"\n")
        partial.flush()
        if not quiet:
            print(f"{Path(job.config.trajectory).stem:<10} {job.setting.label:<26} seed {job.config.seed}: "
                  f"J_true {score.j_true:.3f}  energy {score.energy_j:.2f} J  "
                  f"rms {score.rms_pos_m * 100:.1f} cm{_vo_summary(score)}", flush=True)
    with partial:
        return run_jobs(grid_jobs(settings, trajectories, seeds, out, base), workers, cluster, quiet, line)


def _vo_summary(score) -> str:
    if score.estimator != "vo":
        return ""
    return (f"  deadline misses {score.deadline_missed}, VO degraded {score.vo_degraded} / lost "
            f"{score.vo_lost}, X/U viol. {score.violations}")


def write_report(scores: list, out: Path, note: str, write_scores: bool = True) -> Path:
    agg = aggregate(scores)
    trajs = sorted({s.trajectory for s in scores})
    parts = ["# Experiment report", "", note, ""]
    for traj in trajs:
        parts += [markdown_table(agg, traj, scores), ""]
        png = out / f"performance-{traj}.png"
        plot_performance(agg, traj, png)
        parts += [f"![J_true vs energy, {traj}]({png.name})", ""]
    if write_scores:
        (out / "scores.json").write_bytes(msgspec.json.format(msgspec.json.encode(scores)))
    path = out / "REPORT.md"
    path.write_text("\n".join(parts))
    return path


def add_runner_options(p: argparse.ArgumentParser) -> None:
    """--workers, --cluster, --quiet (parallel.run_jobs)."""
    p.add_argument("--workers", type=int, default=0, help="local processes (0 = every core, 1 = serial)")
    p.add_argument("--cluster", default="", metavar="ADDRESS", help="fly on this Dask distributed "
                   "scheduler (tcp://host:8786) instead of locally; needs contractflight[cluster]")
    p.add_argument("--quiet", action="store_true", help="no per-flight lines and no progress bar")


DEFAULT_TRAJECTORIES = ["deploy/trajectories/hourglass.toml", "deploy/trajectories/spiral.toml"]
#: --terminal: MpcConfig.terminal's values ("" = the stack's MPC config's)
TERMINALS = ["invariant", "tracking", "none"]
#: --error-source: MpcConfig.errors.source's values ("" = the stack's MPC config's)
ERROR_SOURCES = ["estimator", "fused"]


def sensitivity_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight experiment sensitivity",
                                description="sensitivity of the verdict to reference speed, flight volume, "
                                "attitude lag and alpha (paired by seed, 95 % intervals, heat maps)",
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--trajectory", action="append", help="trajectory files (default: hourglass and spiral)")
    p.add_argument("--time-scales", type=float, nargs="+", default=[0.8, 1.0, 1.25, 1.5],
                   help="reference flown S times faster (waypoint times / S)")
    p.add_argument("--volume-scales", type=float, nargs="+", default=[1.0, 0.7],
                   help="X shrunk toward its centre by V, speed limit times V")
    p.add_argument("--lag-scales", type=float, nargs="+", default=[1.0, 1.5],
                   help="the sim's attitude loop L times slower (the lag the MPC's model lacks)")
    p.add_argument("--alphas", type=float, nargs="+", default=list(ALPHAS), help="RAMPC's alphas [1/W]")
    p.add_argument("--terminal", choices=TERMINALS, default="",
                   help="the robust designs' terminal set (default: the stack's MPC config's)")
    p.add_argument("--seeds", type=int, default=5, help="paired flights per setting and cell")
    p.add_argument("--out", default="out/experiment/sensitivity", help="report directory")
    add_runner_options(p)
    p.add_argument("--from-json", type=Path, help="do not fly: rewrite the table and plot from a "
                   "scores-sensitivity.json of an earlier study")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.from_json:
        runs = msgspec.json.decode(args.from_json.read_bytes(), type=list[SensitivityRun])
    else:
        base = FlightConfig(mpc_terminal=args.terminal)
        modes = [m.id for m in stack_profile(base.stack).usable_modes()]
        runs = run_study(args.trajectory or DEFAULT_TRAJECTORIES, args.time_scales, args.volume_scales,
                         study_settings(modes, tuple(args.alphas)), list(range(args.seeds)), base, args.workers,
                         args.cluster, args.quiet, tuple(args.lag_scales))
        (out / "scores-sensitivity.json").write_bytes(msgspec.json.format(msgspec.json.encode(runs)))
    sensitivity_report.plot_heatmaps(runs, out / "sensitivity-heatmaps.png")
    path = out / "SENSITIVITY.md"
    path.write_text(sensitivity_report.markdown_table(runs) + "\n")
    print(f"report: {path}")
    return 0


def main(argv: list[str]) -> int:
    quiet_nodes()
    if argv[:1] == ["sensitivity"]:
        return sensitivity_main(argv[1:])
    if argv[:1] == ["compare"]:
        from services.experiment.compare import main as compare_main

        return compare_main(argv[1:])
    p = argparse.ArgumentParser(prog="contractflight experiment", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--trajectory", action="append", help="trajectory files (default: hourglass and spiral)")
    p.add_argument("--seeds", type=int, default=10, help="paired flights per setting (seeds 0..n-1, the "
                   "same for every setting; the report flew 2)")
    add_runner_options(p)
    p.add_argument("--alphas", type=float, nargs="+", default=[0.0, 0.001, 0.01, 0.1, 1.0],
                   help="alpha values [1/W] for RAMPC / SAMPC / error-aware")
    p.add_argument("--controllers", nargs="+", help="only these controller kinds")
    p.add_argument("--estimator", choices=sorted(STACK_FOR_ESTIMATOR), default="injected",
                   help="the stack flown: injected = " + STACK_FOR_ESTIMATOR["injected"] + " (truth + the "
                        "profiled error, released at t_s + delta); vo = " + STACK_FOR_ESTIMATOR["vo"] +
                        " (the contract VO on the sim's rendered frames)")
    p.add_argument("--stack", help="fly this lockstep stack file instead (overrides --estimator); its MPC "
                                   "service's profile is the experiment's")
    p.add_argument("--modes", type=int, nargs="+",
                   help="modes of the fixed-mode baselines (default: the profile's non-dominated modes)")
    p.add_argument("--time-scale", type=float, default=1.0,
                   help="fly the reference S times faster (waypoint times / S)")
    p.add_argument("--volume-scale", type=float, default=1.0,
                   help="shrink X toward its centre by V (0 < V <= 1), and the speed limit")
    p.add_argument("--terminal", choices=TERMINALS, default="",
                   help="the robust designs' terminal set (default: the stack's MPC config's): invariant "
                   "= Z_f around the hover point, tracking = with an artificial steady state, none = "
                   "only Z_N (no guarantee); docs/mpc.md")
    p.add_argument("--process-accel", type=float, default=0.0, metavar="MPS2",
                   help="the MPC's W: the bound on the model's acceleration residual [m/s^2]; 0 = the stack's "
                   "MPC config's (deploy/mpc.toml: 1.0). Every flight reports how often the residual left it")
    p.add_argument("--error-source", choices=ERROR_SOURCES, default="",
                   help="what the MPC's error sets bound (default: the stack's MPC config's): estimator = each "
                   "mode's own contract, fused = the fused state's profiled contract (docs/mpc.md)")
    p.add_argument("--out", default="out/experiment", help="report directory")
    p.add_argument("--from-json", type=Path, help="do not fly: rewrite REPORT.md and the plots from the "
                   "scores.json of an earlier run")
    args = p.parse_args(argv)
    if args.from_json:
        scores = msgspec.json.decode(args.from_json.read_bytes(), type=list[FlightScore])
        Path(args.out).mkdir(parents=True, exist_ok=True)
        note = f"{len(scores)} flights from {args.from_json.name}."
        print(f"report: {write_report(scores, Path(args.out), note, False)}")
        return 0
    trajs = args.trajectory or DEFAULT_TRAJECTORIES
    base = FlightConfig(stack=args.stack or STACK_FOR_ESTIMATOR[args.estimator], time_scale=args.time_scale,
                        volume_scale=args.volume_scale, mpc_terminal=args.terminal,
                        mpc_process_accel_mps2=args.process_accel, mpc_error_source=args.error_source)
    profile = stack_profile(base.stack)
    modes = args.modes or [m.id for m in profile.usable_modes()]
    grid = default_grid(tuple(args.alphas), tuple(modes))
    if args.controllers:
        grid = [s for s in grid if s.controller in args.controllers]
    out = Path(args.out)
    scores = run_grid(grid, trajs, list(range(args.seeds)), out, base, args.workers, args.cluster, args.quiet)
    note = (f"{len(scores)} lockstep SITL flights ({args.seeds} seeds per setting) of the stack {base.stack} "
            f"(estimator: {scores[0].estimator if scores else '?'}), profile {profile.name}: the stack's real "
            "nodes (sim, bridge with its LET scheduler, estimator, UKF fusion, contract MPC) on the in-process "
            "bus. J_true is eq. (8) on the true state; energy is sum of power(delta_k) * delta_k.")
    path = write_report(scores, out, note)
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
