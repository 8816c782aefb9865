"""The demo flight of `make demo`: the hourglass flown by the lockstep stack's real nodes
(deploy/stacks/lockstep-injected.toml: sim, bridge, truth-injected contract estimator, UKF
fusion, contract MPC on the in-process bus), once by the delay-aware fixed-mode baseline
(mode 3) and once by RAMPC choosing contracts (alpha = 0.01 /W); prints both scores."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from services.experiment.config import FlightConfig, Setting
from services.experiment.flight import Flight, quiet_nodes
from services.experiment.report import plot_flight


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight demo", description=__doc__.splitlines()[0])
    p.add_argument("--trajectory", default="deploy/trajectories/hourglass.toml")
    p.add_argument("--stack", default=FlightConfig().stack, help="the lockstep stack file flown")
    p.add_argument("--out", default="out/demo", help="where the flight plot goes")
    args = p.parse_args(argv)
    quiet_nodes()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"  stack {args.stack}: offboard, arm, take-off, then the reference", flush=True)
    ok = True
    for setting in (Setting(controller="fixed_rmpc", fixed_mode=3), Setting(controller="rampc", alpha=0.01)):
        flight = Flight(setting, FlightConfig(stack=args.stack, trajectory=args.trajectory))
        wall0 = time.perf_counter()
        score = flight.run()
        wall = time.perf_counter() - wall0
        fractions = " ".join(f"{m}:{f:.2f}" for m, f in score.mode_fraction.items())
        print(f"  {setting.label:<22} {score.trajectory}: J_true {score.j_true:.3f}, estimator energy "
              f"{score.energy_j:.2f} J, position error rms {score.rms_pos_m * 100:.1f} cm / max "
              f"{score.max_pos_m * 100:.1f} cm, modes {fractions}, X/U violations {score.violations}, "
              f"late setpoints {score.late}, fallbacks {score.fallbacks}, MPC {score.mean_solve_ms:.2f} ms/step; "
              f"{flight.sim_seconds:.1f} s flown in {wall:.1f} s ({flight.sim_seconds / wall:.0f}x real time)",
              flush=True)
        png = out / f"demo-{setting.controller}.png"
        plot_flight(flight.log.arrays(), setting.label, png)
        ok &= score.violations == 0 and score.rms_pos_m < 0.5
    print(f"  plots: {out}/demo-*.png")
    return 0 if ok else 1
