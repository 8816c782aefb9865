"""`contractflight experiment sensitivity`: does co-design pay when the constraints bind?
(DESIGN.md §7). Flies a small grid of reference speed (time scale S) x flight volume
(volume scale V, scaling.py) per trajectory, with the fixed-mode RMPC at every usable mode
of the profile, RAMPC at alpha 0 and 0.01 and the error-aware selection at alpha 0, and
reports per cell the best baseline, each co-designed setting's J_true and estimator energy
relative to it, and any X/U violation or fallback.
"""
from __future__ import annotations

from pathlib import Path

import msgspec

from services.experiment.config import FlightConfig, Setting
from services.experiment.metrics import FlightScore
from services.experiment.parallel import Job, run_jobs
from services.experiment.scaling import time_scaled
from services.mpc.reference import load_trajectory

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
              settings: list[Setting], seeds: list[int], base: FlightConfig, workers: int = 0,
              cluster: str = "", quiet: bool = False) -> list[SensitivityRun]:
    """Every (trajectory, S, V, setting, seed) flight on parallel.run_jobs, in that order."""
    jobs, speed = [], {}
    for traj in trajectories:
        for s in time_scales:
            speed[(traj, s)] = time_scaled(load_trajectory(traj), s).max_speed_mps()
            for v in volume_scales:
                jobs += [Job(setting, msgspec.structs.replace(base, trajectory=traj, seed=seed, time_scale=s,
                                                              volume_scale=v))
                         for setting in settings for seed in seeds]

    def line(job: Job, score: FlightScore) -> None:
        c = job.config
        if not quiet:
            print(f"{Path(c.trajectory).stem:<10} S={c.time_scale:<5g} V={c.volume_scale:<4g} "
                  f"{job.setting.label:<20} seed {c.seed}: J_true {score.j_true:.3f} energy "
                  f"{score.energy_j:.2f} J viol {score.violations} fb {score.fallbacks}", flush=True)
    scores = run_jobs(jobs, workers, cluster, quiet, line)
    return [SensitivityRun(trajectory=Path(j.config.trajectory).stem, time_scale=j.config.time_scale,
                           volume_scale=j.config.volume_scale,
                           ref_max_speed_mps=speed[(j.config.trajectory, j.config.time_scale)], score=sc)
            for j, sc in zip(jobs, scores, strict=True)]
