"""`contractflight experiment sensitivity`: when does co-design pay? (DESIGN.md §7). Flies a
grid of reference speed (time scale S) x flight-volume margin (volume scale V, scaling.py) x
attitude lag (the sim's attitude loop L times slower, FlightConfig.attitude_lag_scale) per
trajectory, with the fixed-mode RMPC at every usable mode of the profile and RAMPC at each
alpha, paired by seed; the report (sensitivity_report.py) gives per cell the best fixed mode
and each alpha's J_true against it with a paired 95 % interval, as a table and heat maps.
"""
from __future__ import annotations

from pathlib import Path

import msgspec

from services.experiment.config import FlightConfig, Setting
from services.experiment.metrics import FlightScore
from services.experiment.parallel import Job, run_jobs
from services.experiment.scaling import time_scaled
from services.mpc.reference import load_trajectory

#: the alphas [1/W] of the co-designed setting (RAMPC, Algorithm 1) the study flies by default
ALPHAS = (0.0, 0.01, 1.0)


def codesign(alphas: tuple[float, ...] = ALPHAS) -> tuple[Setting, ...]:
    """The co-designed settings compared with the best fixed mode, in table order."""
    return tuple(Setting(controller="rampc", alpha=a) for a in alphas)


class SensitivityRun(msgspec.Struct, kw_only=True):
    """One flight of the study: its cell (trajectory file stem, S, V, attitude lag scale),
    reference max speed [m/s]."""

    trajectory: str
    time_scale: float
    volume_scale: float
    ref_max_speed_mps: float
    score: FlightScore
    attitude_lag_scale: float = 1.0


def study_settings(modes: list[int], alphas: tuple[float, ...] = ALPHAS) -> list[Setting]:
    return [Setting(controller="fixed_rmpc", fixed_mode=m) for m in modes] + list(codesign(alphas))


def run_study(trajectories: list[str], time_scales: list[float], volume_scales: list[float],
              settings: list[Setting], seeds: list[int], base: FlightConfig, workers: int = 0,
              cluster: str = "", quiet: bool = False, lag_scales: tuple[float, ...] = (1.0,)
              ) -> list[SensitivityRun]:
    """Every (trajectory, S, V, lag, setting, seed) flight on parallel.run_jobs, in that order."""
    jobs, speed = [], {}
    for traj in trajectories:
        for s in time_scales:
            speed[(traj, s)] = time_scaled(load_trajectory(traj), s).max_speed_mps()
            for v in volume_scales:
                for lag in lag_scales:
                    jobs += [Job(setting, msgspec.structs.replace(
                        base, trajectory=traj, seed=seed, time_scale=s, volume_scale=v, attitude_lag_scale=lag))
                        for setting in settings for seed in seeds]

    def line(job: Job, score: FlightScore) -> None:
        c = job.config
        if not quiet:
            print(f"{Path(c.trajectory).stem:<10} S={c.time_scale:<5g} V={c.volume_scale:<4g} "
                  f"lag x{c.attitude_lag_scale:<4g} {job.setting.label:<20} seed {c.seed}: J_true "
                  f"{score.j_true:.3f} energy {score.energy_j:.2f} J viol {score.violations} "
                  f"fb {score.fallbacks}", flush=True)
    scores = run_jobs(jobs, workers, cluster, quiet, line)
    return [SensitivityRun(trajectory=Path(j.config.trajectory).stem, time_scale=j.config.time_scale,
                           volume_scale=j.config.volume_scale, attitude_lag_scale=j.config.attitude_lag_scale,
                           ref_max_speed_mps=speed[(j.config.trajectory, j.config.time_scale)], score=sc)
            for j, sc in zip(jobs, scores, strict=True)]
