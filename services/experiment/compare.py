"""`contractflight experiment compare BASE OTHER`: two grids' scores (scores.json files of
`experiment`) flown on the same seeds, setting by setting: each (trajectory, setting) both
grids flew, OTHER against BASE paired by seed (paired.py: the mean relative difference and
its 95 % t-interval, * = significant), with the shares of steps outside W / W_hat, the
fallbacks and OTHER's mode fractions. E.g. the fused against the estimator's contracts, or
the tracking terminal set against Z_f (docs/EXPERIMENT.md)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import msgspec

from services.experiment.metrics import FlightScore
from services.experiment.paired import by_seed, paired_interval
from services.experiment.report import aggregate


def load_scores(path: Path) -> list[FlightScore]:
    """A scores.json of `experiment`; SystemExit naming the file when it is not one."""
    try:
        return msgspec.json.decode(path.read_bytes(), type=list[FlightScore])
    except (OSError, msgspec.DecodeError, msgspec.ValidationError) as e:
        raise SystemExit(f"contractflight experiment compare: {path}: not a scores file: {e}") from None


def compare_table(base: list[FlightScore], other: list[FlightScore], names: tuple[str, str]) -> str:
    """The module doc's table, one row per (trajectory, setting) in both, sorted."""
    a, b = aggregate(base), aggregate(other)
    n0, n1 = names
    lines = [f"| trajectory | setting | J_true {n0} | J_true {n1} | {n1} vs {n0} (95 % CI) | "
             f"outside W (%): {n0} -> {n1} | outside W_hat (%): {n0} -> {n1} | fallbacks {n0} / {n1} | "
             f"modes {n1} |", "|---|---|---|---|---|---|---|---|---|"]
    for traj, label in sorted(set(a) & set(b)):
        ja = by_seed([s for s in base if s.trajectory == traj])[label]
        jb = by_seed([s for s in other if s.trajectory == traj])[label]
        x, y = a[(traj, label)], b[(traj, label)]
        modes = "/".join(f"{v:.2f}" for v in y["modes"].values())
        lines.append(f"| {traj} | {label} | {x['j_true']:.3f} | {y['j_true']:.3f} | {paired_interval(jb, ja).text()} | "
                     f"{100 * x['residual_outside']:.1f} -> {100 * y['residual_outside']:.1f} | "
                     f"{100 * x['w_hat_outside']:.1f} -> {100 * y['w_hat_outside']:.1f} | "
                     f"{x['fallbacks']} / {y['fallbacks']} | {modes} |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight experiment compare", description=__doc__.split("\n\n")[0])
    p.add_argument("base", type=Path, help="scores.json of the reference grid")
    p.add_argument("other", type=Path, help="scores.json of the grid compared with it (the same seeds)")
    p.add_argument("--names", nargs=2, default=("base", "other"), metavar=("BASE", "OTHER"),
                   help="column names of the two grids")
    args = p.parse_args(argv)
    table = compare_table(load_scores(args.base), load_scores(args.other), tuple(args.names))
    if table.count("\n") < 2:
        print("contractflight experiment compare: the two grids have no (trajectory, setting) in common",
              file=sys.stderr)
        return 2
    print(table)
    return 0
