"""`contractflight profile fused`: measure each mode's FusedContract (schemas/profile.py), the
error of the fused state the MPC sees while the estimator flies that mode, and write it into
the profile. Every mode flies --flights closed-loop lockstep flights of the stack's real
nodes (the fixed-mode robust MPC on the estimator's own contract) along random smooth
references (services/profiler/sitl_flight.py: never the experiment's hourglass or spiral),
seeds --seed.. ; fused_profile.py turns their fused-error figures into the contract."""
from __future__ import annotations

import argparse
import datetime
import sys
from pathlib import Path

from schemas.profile import ContractProfile, FusedContract, save_profile
from services.experiment.config import STACK_FOR_ESTIMATOR, FlightConfig, Setting
from services.experiment.fused_error import FusedErrorFigures
from services.experiment.metrics import FlightScore
from services.experiment.parallel import Job, fly_job, run_jobs
from services.profiler.fused_profile import DEFAULT_MARGIN, fused_contract, with_fused
from services.profiler.sitl_flight import SitlFlightConfig, write_reference


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="contractflight profile fused", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--stack", default=STACK_FOR_ESTIMATOR["injected"],
                   help="lockstep stack flown; its MPC's profile is the one profiled")
    p.add_argument("--flights", type=int, default=8, help="flights per mode")
    p.add_argument("--seed", type=int, default=200, help="first seed (references and noise); keep it apart "
                   "from the experiment's seeds 0..9")
    p.add_argument("--duration", type=float, default=16.0, help="reference length [s]")
    p.add_argument("--speed", type=float, nargs=2, default=(0.4, 1.0), metavar=("MIN", "MAX"),
                   help="mean speed of a reference segment [m/s] (min-jerk peaks at 1.875x)")
    p.add_argument("--margin", type=float, default=DEFAULT_MARGIN,
                   help="factor on the largest error and increment seen (a sample's maximum is below the bound)")
    p.add_argument("--workdir", default="build/fused-profile", help="where the references are written")
    p.add_argument("--out", default="", help="profile TOML to write (default build/profiles/<name>.toml)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.add_argument("--workers", type=int, default=0, help="local processes (0 = every core, 1 = serial)")
    p.add_argument("--quiet", action="store_true", help="no per-flight lines and no progress bar")
    return p


def profiling_jobs(profile: ContractProfile, args: argparse.Namespace) -> list[Job]:
    """--flights flights per usable mode, flight k of every mode on the same reference and seed."""
    work = Path(args.workdir)
    work.mkdir(parents=True, exist_ok=True)
    ref_cfg = SitlFlightConfig(duration_s=args.duration, mean_speed_mps=tuple(args.speed))
    jobs = []
    for k in range(args.flights):
        seed = args.seed + k
        ref = write_reference(work / f"fused-{seed}.toml", ref_cfg, seed)
        cfg = FlightConfig(stack=args.stack, trajectory=str(ref), seed=seed, mpc_error_source="estimator")
        jobs += [Job(Setting(controller="fixed_rmpc", fixed_mode=m.id), cfg) for m in profile.usable_modes()]
    return jobs


def fly_or_reason(job: Job) -> FlightScore | str:
    """The job's score, or why it has none (a flight that failed safe before its reference)."""
    try:
        return fly_job(job)
    except RuntimeError as e:
        return str(e)


def _contracts(profile: ContractProfile, jobs: list[Job], results: list, margin: float
               ) -> tuple[dict[int, FusedContract], list[str]]:
    """Each usable mode's contract over its flights that flew the whole reference, and one
    line per flight left out (failed safe, or no score)."""
    left_out: list[str] = []
    figures: dict[int, list[FusedErrorFigures]] = {m.id: [] for m in profile.usable_modes()}
    for job, res in zip(jobs, results, strict=True):
        why = res if isinstance(res, str) else res.failsafe
        if why or res.fused is None:
            left_out.append(f"{job.setting.label} seed {job.config.seed}: {why or 'no fused figures'}")
        else:
            figures[job.setting.fixed_mode].append(res.fused)
    empty = [i for i, f in figures.items() if not f]
    if empty:
        raise ValueError(f"modes {empty}: no flight flew its reference, no contract: " + "; ".join(left_out))
    return {i: fused_contract(f, margin) for i, f in figures.items()}, left_out


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    from services.experiment.flight import quiet_nodes, stack_profile

    quiet_nodes()
    profile = stack_profile(args.stack)
    out = Path(args.out or f"build/profiles/{profile.name}.toml")
    if out.exists() and not args.force:
        print(f"contractflight profile fused: {out} exists; not overwritten (give --force)", file=sys.stderr)
        return 2
    jobs = profiling_jobs(profile, args)
    print(f"profiling the fused error of {profile.name!r}: {len(jobs)} flights of {args.stack}", file=sys.stderr)
    results = run_jobs(jobs, args.workers, quiet=args.quiet, worker=fly_or_reason)
    try:
        contracts, left_out = _contracts(profile, jobs, results, args.margin)
    except ValueError as e:
        print(f"contractflight profile fused: {e}; no profile written", file=sys.stderr)
        return 1
    for line in left_out:
        print(f"left out: {line}", file=sys.stderr)
    how = (f"{args.flights} closed-loop lockstep flights per mode of {args.stack} (fixed-mode robust MPC on the "
           f"estimator's contract), random smooth references of {args.duration:g} s at {args.speed[0]:g}-"
           f"{args.speed[1]:g} m/s mean segment speed, seeds {args.seed}-{args.seed + args.flights - 1}; bounds = "
           f"{args.margin:g} x the largest error / increment seen, stds = rms; "
           + (f"left out ({len(left_out)}): {'; '.join(left_out)}; " if left_out else "")
           + f"{datetime.date.today().isoformat()} (contractflight profile fused)")
    save_profile(with_fused(profile, contracts, how), out)
    for mode_id, c in contracts.items():
        print(f"mode {mode_id}: fused eps {_cm(c.epsilon_m)} cm, eps_v {_cm(c.epsilon_vel_mps)} cm/s, "
              f"increments {_cm(c.increment_m)} cm / {_cm(c.increment_vel_mps)} cm/s ({c.steps} steps)")
    print(f"wrote {out}")
    return 0


def _cm(v: tuple[float, float, float]) -> str:
    return "/".join(f"{x * 100:.2f}" for x in v)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))


