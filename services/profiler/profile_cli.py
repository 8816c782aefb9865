"""`contractflight profile`: profile the VO over recorded flights (or freshly generated
synthetic sim flights and/or closed-loop SITL flights of the sim) and write the contract
profile + the two PNG figures."""
from __future__ import annotations

import argparse
import datetime
import sys
from collections.abc import Callable
from pathlib import Path

from schemas.profile import save_profile
from schemas.stack import load_toml_struct
from services.profiler.dataset_check import MissingStreams, require_streams
from services.profiler.flight_replay import load_flight
from services.profiler.profile_plots import plot_compute_cdf, plot_error_delay
from services.profiler.profiler import ProfilerConfig, profile_flights
from services.profiler.synth_flight import SynthFlightConfig, record_synthetic_flight
from services.profiler.trajectory import TrajectoryConfig


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="contractflight profile", description=__doc__,
                                epilog="`contractflight profile import --help`: make a data set from a video + an "
                                       "autopilot log, or a recording + motion capture (docs/VO.md walkthrough). "
                                       "`contractflight profile fused --help`: measure the fused state's error "
                                       "per mode (the contract the MPC's sets use, docs/mpc.md)")
    p.add_argument("datasets", nargs="*", help="data set files (.mcap recordings, e.g. from `contractflight record`)")
    p.add_argument("--synthetic", type=int, default=0, metavar="N",
                   help="generate N random synthetic sim flights (renderer + smooth trajectories) first")
    p.add_argument("--sitl", type=int, default=0, metavar="N",
                   help="fly N closed-loop lockstep sim flights (MPC on the truth-injected estimator, "
                        "random smooth references, camera rendering; services/profiler/sitl_flight.py) first")
    p.add_argument("--duration", type=float, default=20.0, help="synthetic flight length [s]")
    p.add_argument("--grounds", default="mat", help="grounds of the synthetic flights, cycled per flight: "
                   "mat,grass,gravel,brick (the photographs need scikit-image)")
    p.add_argument("--altitudes", default="1.0", help="mean heights of the synthetic flights [m], cycled")
    p.add_argument("--amplitudes", default="0.5", help="horizontal amplitudes of the synthetic flights [m] "
                   "(speed: up to ~1.5 m/s at 1.0), cycled")
    p.add_argument("--compute-clock", choices=["wall", "cpu", "model"],
                   help="compute time: wall, the VO thread's CPU time (a shared machine), or the cost model "
                        "(overrides config)")
    p.add_argument("--sitl-duration", type=float, default=16.0, help="SITL reference length [s]")
    p.add_argument("--seed", type=int, default=100, help="first seed of the synthetic and SITL flights")
    p.add_argument("--workdir", default="build/vo-datasets",
                   help="generated flights go to <workdir>/<name>-<UTC time>/, one directory per run")
    p.add_argument("--config", help="ProfilerConfig TOML (knob grid, watts per core)")
    p.add_argument("--watts-per-core", type=float, help="CPU power while computing [W] (overrides config)")
    p.add_argument("--name", default="sim-vo", help="profile name")
    p.add_argument("--out", default="", help="profile TOML to write (default build/profiles/<name>.toml)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.add_argument("--plots", default="", help="directory for the PNG figures (default: beside --out)")
    return p


_KINDS = {"synth": "kinematic synthetic flights, services/profiler/synth_flight.py",
          "sitl": "closed-loop lockstep sim flights, MPC on the truth-injected estimator, "
                  "services/profiler/sitl_flight.py",
          "recorded": "data sets given on the command line (recorded flights)"}


def _dataset_label(generated: dict[str, list[Path]], given: list[Path], n_frames: int) -> str:
    """What the data sets are: each file by its kind (generated ones by how, given ones as recorded)."""
    groups = {**generated, "recorded": given}
    parts = [f"{kind}: {', '.join(p.name for p in paths)} ({_KINDS[kind]})" for kind, paths in groups.items() if paths]
    return f"{sum(map(len, groups.values()))} flights, {n_frames} frames; " + "; ".join(parts)


def _synth(args: argparse.Namespace, seed: int) -> SynthFlightConfig:
    """The synthetic flight of a seed: ground, height and amplitude cycled over the lists."""
    k = seed - args.seed
    pick = lambda text: text.split(",")[k % len(text.split(","))]  # noqa: E731
    trajectory = TrajectoryConfig(altitude_m=float(pick(args.altitudes)), horizontal_amp_m=float(pick(args.amplitudes)))
    return SynthFlightConfig(duration_s=args.duration, ground=pick(args.grounds), trajectory=trajectory)


def _record(args: argparse.Namespace, n: int, kind: str, record: Callable[[Path, int], int]) -> list[Path]:
    """Generate n flights ``<kind>-<seed>.mcap`` with record(path, seed), in this run's own
    directory under the workdir (args.run_dir: a recording never overwrites a file, and a
    rerun of the same command must not fail on the last run's flights)."""
    work = Path(args.run_dir)
    work.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(n):
        path = work / f"{kind}-{args.seed + k}.mcap"
        print(f"recording {kind} flight {k + 1}/{n} -> {path}", file=sys.stderr, flush=True)
        print(f"  {record(path, args.seed + k)} frames", file=sys.stderr)
        paths.append(path)
    return paths


def main(argv: list[str]) -> int:
    if argv and argv[0] == "import":
        from services.profiler.import_cli import main as import_main

        return import_main(argv[1:])
    if argv and argv[0] == "fused":
        from services.profiler.fused_cli import main as fused_main

        return fused_main(argv[1:])
    args = _parser().parse_args(argv)
    args.run_dir = str(Path(args.workdir) / f"{args.name}-{datetime.datetime.now(datetime.UTC):%Y%m%dT%H%M%S}")
    config = load_toml_struct(args.config, ProfilerConfig) if args.config else ProfilerConfig()
    if args.watts_per_core is not None:
        config.watts_per_core_w = args.watts_per_core
    if args.compute_clock:
        config.compute_clock = args.compute_clock
    given = [Path(d) for d in args.datasets]
    out = Path(args.out or f"build/profiles/{args.name}.toml")
    if out.exists() and not args.force:
        print(f"contractflight profile: {out} exists; not overwritten (give --force)", file=sys.stderr)
        return 2
    try:
        for p in given:
            for w in require_streams(p).warnings:
                print(f"{p}: {w}", file=sys.stderr)
    except MissingStreams as e:
        print(f"contractflight profile: {e}", file=sys.stderr)
        return 2
    generated = {"synth": _record(args, args.synthetic, "synth",
                                  lambda path, seed: record_synthetic_flight(path, _synth(args, seed), seed))}
    if args.sitl:  # imported here: profiling recorded flights needs neither the sim nor the experiment
        from services.profiler.sitl_flight import SitlFlightConfig, record_sitl_flight
        sitl = SitlFlightConfig(duration_s=args.sitl_duration)
        generated["sitl"] = _record(args, args.sitl, "sitl", lambda path, seed: record_sitl_flight(path, sitl, seed))
    paths = [p for ps in generated.values() for p in ps] + given
    if not paths:
        print("contractflight profile: give data set files, --synthetic N or --sitl N", file=sys.stderr)
        return 2
    flights = [load_flight(p) for p in paths]
    dataset = _dataset_label(generated, given, sum(len(f.frames) for f in flights))
    profile, runs = profile_flights(flights, config, args.name, dataset,
                                    progress=lambda s: print(s, file=sys.stderr, flush=True))
    out.parent.mkdir(parents=True, exist_ok=True)
    save_profile(profile, out)
    plots = Path(args.plots) if args.plots else out.parent
    plots.mkdir(parents=True, exist_ok=True)
    fig9 = plot_error_delay(profile, plots / f"{args.name}-error-delay.png")
    fig17 = plot_compute_cdf(runs, plots / f"{args.name}-compute-cdf.png")
    for m in profile.modes:
        print(f"mode {m.id}: #C={m.knobs.n_corners:4d} delta={m.delta_s * 1e3:6.2f} ms "
              f"eps={m.epsilon_m * 100:5.2f} cm eps_v={m.epsilon_vel_mps:.3f} m/s breach={m.breach_fraction:.1%} "
              f"E={m.energy_per_frame_j * 1e3:.2f} mJ{'  dominated' if m.dominated else ''}")
    print(f"wrote {out}, {fig9}, {fig17}")
    return 0
