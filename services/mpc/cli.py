"""`contractflight mpc`: the contract MPC.

  contractflight mpc sets --profile deploy/profiles/paper-odroid-svo.toml
      compute (or load from the cache) the tightened sets and print, per mode, the
      tightened flight volume, speed and input ranges at the horizon end and the terminal
      set's extent; exit 2 with a clear message when a mode's sets are empty.
  contractflight mpc run [--config deploy/mpc.toml] [--stack ...]
      run the MPC node on the bus.
"""
from __future__ import annotations

import argparse
import sys

import msgspec
import numpy as np

from schemas.profile import ProfileError, load_profile
from schemas.stack import StackError
from services.mpc.config import MpcConfig, load_mpc_config, with_error_source
from services.mpc.controller import load_design
from services.mpc.invariant import EmptySetError
from services.mpc.modesets import Design
from services.mpc.sets import MissingFusedContract


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="contractflight mpc", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("sets", help="print the tightened sets per mode (refuse if empty)")
    s.add_argument("--profile", required=True, help="contract profile TOML")
    s.add_argument("--config", default="deploy/mpc.toml", help="MPC config TOML")
    s.add_argument("--kind", choices=["robust", "stochastic", "classical"], default="robust",
                   help="robust: RAMPC eq. (13); stochastic: SAMPC eq. (32-33)")
    s.add_argument("--error-model", choices=["independent", "increment"],
                   help="override [errors].kind of the config")
    s.add_argument("--error-source", choices=["estimator", "fused"],
                   help="override [errors].source of the config (fused: the profile's [modes.fused])")
    s.add_argument("--no-cache", action="store_true", help="recompute, do not use the cache")
    sub.add_parser("run", help="run the MPC node (see `contractflight mpc run --help`)",
                   add_help=False)
    return p


def _interval(lo: np.ndarray, hi: np.ndarray, axis: int, coord: int) -> str:
    """"[lo, hi]" of one axis coordinate of a box (rows: axes, columns: position, speed, input)."""
    return f"[{lo[axis, coord]:.2f}, {hi[axis, coord]:.2f}]"


def format_design(design: Design) -> str:
    lines = [f"{design.kind} sets, horizon N = {design.horizon}, T = {design.period_s} s",
             "| mode | delta + L (s) | volume Z_N (m^3) | north (m) | east (m) | altitude (m) "
             "| speed n/e/d (m/s) | tilt (rad) | thrust (m/s^2) | Z_f rows |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for j, md in enumerate(design.modes):
        ps = design.pairs[(j, j)]
        lo, hi = ps.lo[-1], ps.hi[-1]
        alt = f"[{-hi[2, 0]:.2f}, {-lo[2, 0]:.2f}]"
        speed = "/".join(f"{hi[a, 1]:.2f}" for a in range(3))
        rows = sum(t.h.size for t in ps.terminal)
        lines.append(f"| {md.mode_id} | {md.delta_s:.3f} | {design.volume_m3(j):.2f} | "
                     f"{_interval(lo, hi, 0, 0)} | {_interval(lo, hi, 1, 0)} | {alt} | {speed} | "
                     f"{hi[0, 2]:.3f} | {_interval(lo, hi, 2, 2)} | {rows} |")
    return "\n".join(lines)


def cmd_sets(args: argparse.Namespace) -> int:
    try:
        profile = load_profile(args.profile)
        config = load_mpc_config(args.config) if args.config else MpcConfig()
    except (ProfileError, StackError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.error_model:
        config = msgspec.structs.replace(
            config, errors=msgspec.structs.replace(config.errors, kind=args.error_model))
    config = msgspec.structs.replace(config, errors=with_error_source(config.errors, args.error_source))
    if args.no_cache:
        config = msgspec.structs.replace(config, cache_dir="")
    try:
        design = load_design(profile, config, args.kind)
    except MissingFusedContract as e:
        print(f"error: {args.profile}: {e}", file=sys.stderr)
        return 2
    except EmptySetError as e:
        print(f"refused: the {args.kind} sets of profile {profile.name!r} with error model "
              f"{config.errors.kind!r} are empty: {e}. No controller can guarantee the "
              f"constraints for this mode; enlarge X/U, lower the error bounds or change "
              f"[errors] in {args.config}.", file=sys.stderr)
        return 2
    print(f"profile {profile.name}, error model {config.errors.kind}, error source {config.errors.source}")
    print(format_design(design))
    return 0


def main(argv: list[str]) -> int:
    if argv[:1] == ["run"]:
        from services.mpc.node import main as node_main
        return node_main(argv[1:])
    args = _parser().parse_args(argv)
    return cmd_sets(args)
