"""`contractflight experiment sensitivity`: does co-design pay when the constraints bind?
(DESIGN.md §7). Flies a small grid of reference speed (time scale S) x flight volume
(volume scale V, scaling.py) per trajectory, with the fixed-mode RMPC at every usable mode
of the profile, RAMPC at alpha 0 and 0.01 and the error-aware selection at alpha 0, and
reports per cell the best baseline, each co-designed setting's J_true and estimator energy
relative to it, and any X/U violation or fallback.
"""
from __future__ import annotations

import time
from pathlib import Path

import msgspec

from services.experiment.config import FlightConfig, Setting
from services.experiment.flight import Flight
from services.experiment.metrics import FlightScore

#: the co-designed settings compared with the best fixed mode, in table order
CODESIGN = (Setting(controller="rampc", alpha=0.0), Setting(controller="rampc", alpha=0.01),
            Setting(controller="error_aware", alpha=0.0))


class SensitivityRun(msgspec.Struct, kw_only=True):
    """One flight of the study: its cell (trajectory file stem, S, V), reference max speed [m/s]."""

    trajectory: str
    time_scale: float
    volume_scale: float
    ref_max_speed_mps: float
    score: FlightScore


def study_settings(modes: list[int]) -> list[Setting]:
    return [Setting(controller="fixed_rmpc", fixed_mode=m) for m in modes] + list(CODESIGN)


def run_study(trajectories: list[str], time_scales: list[float], volume_scales: list[float],
              settings: list[Setting], seeds: list[int], base: FlightConfig) -> list[SensitivityRun]:
    runs, t0 = [], time.monotonic()
    total = len(trajectories) * len(time_scales) * len(volume_scales) * len(settings) * len(seeds)
    for traj in trajectories:
        for s in time_scales:
            for v in volume_scales:
                for setting in settings:
                    for seed in seeds:
                        cfg = msgspec.structs.replace(base, trajectory=traj, seed=seed, time_scale=s, volume_scale=v)
                        flight = Flight(setting, cfg)
                        score = flight.run()
                        runs.append(SensitivityRun(trajectory=Path(traj).stem, time_scale=s, volume_scale=v,
                                                   ref_max_speed_mps=flight.trajectory.max_speed_mps(),
                                                   score=score))
                        eta = (time.monotonic() - t0) / len(runs) * (total - len(runs))
                        print(f"[{len(runs)}/{total}] {Path(traj).stem:<10} S={s:<5g} V={v:<4g} "
                              f"{setting.label:<20} seed {seed}: J_true {score.j_true:.3f} energy "
                              f"{score.energy_j:.2f} J viol {score.violations} fb {score.fallbacks} "
                              f"(eta {eta:.0f} s)", flush=True)
    return runs
