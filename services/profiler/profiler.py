"""The profiler (report Sec. VII-A, Fig. 8): replay recorded flights at every knob
setting and summarise each setting as a contract mode (DESIGN.md §5):

- delta = p90 of the per-frame compute time (Fig. 17 is its CDF);
- epsilon = inf-norm over x, y, z of the per-axis p90 absolute position error (Fig. 9);
- sigma = per-axis error std; the same two for the velocity error;
- energy per frame = thread CPU time x watts_per_core_w (power_source "cpu_time_x_watts");
  power = energy / delta;
- a mode is dominated when another has both smaller delta and smaller epsilon.
"""
from __future__ import annotations

import datetime
import platform
from collections.abc import Callable
from typing import Literal

import msgspec
import numpy as np

from schemas.frames import vec3
from schemas.profile import ContractProfile, Knobs, Measurement, Mode, validate_profile
from services.profiler.flight_eval import FlightResult, run_modes_interleaved
from services.profiler.flight_replay import Flight
from services.vo.vo_config import VoConfig, VoMode


def default_knob_grid() -> list[Knobs]:
    """A ladder: each step adds corners (#C 15..400), pyramid levels, KLT iterations and
    refinement iterations together. Windows stay small (7..11 px): on the sim's frames a
    larger window costs time and, with the camera rotating, tracks worse, not better."""
    ladder = [(15, 1, 7, 5, 1), (30, 1, 7, 8, 2), (60, 2, 9, 10, 2), (100, 2, 9, 15, 3),
              (150, 3, 11, 20, 5), (220, 3, 11, 25, 8), (300, 3, 11, 30, 10), (400, 3, 11, 30, 10)]
    return [Knobs(n_corners=c, pyramid_levels=lv, klt_window_px=w, klt_iterations=it, refine_iterations=r)
            for c, lv, w, it, r in ladder]


class ProfilerConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """knobs: settings to profile. watts_per_core_w: CPU power while computing [W].
    run_deadline_s: deadline while profiling (just below the frame period: never binds).
    skip_frames: initial frames of each flight left out of the statistics.
    compute_clock: "wall" measures compute time (perf_counter, thread CPU time: a real
    profile); "model" takes it from vo.cost_model (deterministic: tests, reproducible runs)."""

    knobs: list[Knobs] = msgspec.field(default_factory=default_knob_grid)
    watts_per_core_w: float = 2.5
    run_deadline_s: float = 0.045
    skip_frames: int = 3
    compute_clock: Literal["wall", "model"] = "wall"
    vo: VoConfig = msgspec.field(default_factory=VoConfig)


class ModeRun(msgspec.Struct, kw_only=True):
    """All frames of all flights at one knob setting (for the plots)."""

    knobs: Knobs
    compute_s: np.ndarray
    cpu_s: np.ndarray
    pos_err: np.ndarray
    vel_err: np.ndarray


def _concat(knobs: Knobs, results: list[FlightResult], skip: int) -> ModeRun:
    cat = lambda name: np.concatenate([getattr(r, name)[skip:] for r in results])  # noqa: E731
    return ModeRun(knobs=knobs, compute_s=cat("compute_s"), cpu_s=cat("cpu_s"),
                   pos_err=cat("pos_err"), vel_err=cat("vel_err"))


def _p90_abs(err: np.ndarray) -> np.ndarray:
    return np.nanpercentile(np.abs(err), 90, axis=0)


def summarise(run: ModeRun, mode_id: int, watts_per_core_w: float) -> Mode:
    """One Mode from a knob setting's frames."""
    delta = float(np.percentile(run.compute_s, 90))
    energy = float(np.mean(run.cpu_s)) * watts_per_core_w
    return Mode(
        id=mode_id, knobs=run.knobs, delta_s=delta,
        epsilon_m=float(np.max(_p90_abs(run.pos_err))),
        sigma_m=vec3(np.nanstd(run.pos_err, axis=0)),
        epsilon_vel_mps=float(np.max(_p90_abs(run.vel_err))),
        sigma_vel_mps=vec3(np.nanstd(run.vel_err, axis=0)),
        power_w=energy / delta, energy_per_frame_j=energy)


def mark_dominated(modes: list[Mode]) -> list[Mode]:
    """Copies with ``dominated`` set where another mode has smaller delta and epsilon."""
    return [msgspec.structs.replace(m, dominated=any(
        o.delta_s < m.delta_s and o.epsilon_m < m.epsilon_m for o in modes if o is not m)) for m in modes]


_CLOCK_NOTE = {
    "wall": "delta = p90 compute time (wall, perf_counter, frame arrival to estimate)",
    "model": "delta = p90 compute time of the VO's stage cost model (modelled, not measured)",
}


def profile_flights(flights: list[Flight], config: ProfilerConfig, name: str, dataset: str,
                    progress: Callable[[str], None] = lambda s: None) -> tuple[ContractProfile, list[ModeRun]]:
    """Run every knob setting over every flight; the profile (modes by delta) and raw runs."""
    cost_model = config.vo.cost_model if config.compute_clock == "model" else None
    vo_modes = [VoMode(mode_id=i, knobs=k, deadline_s=config.run_deadline_s) for i, k in enumerate(config.knobs)]
    per_flight = []
    for j, flight in enumerate(flights):
        progress(f"[{j + 1}/{len(flights)}] {flight.name}: {len(flight.frames)} frames x {len(vo_modes)} knob settings")
        per_flight.append(run_modes_interleaved(flight, vo_modes, config.vo, cost_model))
    runs = [_concat(k, [res[i] for res in per_flight], config.skip_frames) for i, k in enumerate(config.knobs)]
    modes = [summarise(r, 0, config.watts_per_core_w) for r in runs]
    order = np.argsort([m.delta_s for m in modes], kind="stable")
    modes = mark_dominated([msgspec.structs.replace(modes[k], id=i) for i, k in enumerate(order)])
    runs = [runs[k] for k in order]
    period = float(np.median(np.diff([f.stamp_ns for f in flights[0].frames]))) * 1e-9
    profile = ContractProfile(
        name=name, frame_period_s=period, estimator="vo",
        measurement=Measurement(
            machine=f"{platform.node()} {platform.machine()} {platform.processor() or ''}".strip(),
            dataset=dataset, date=datetime.date.today().isoformat(), power_source="cpu_time_x_watts",
            watts_per_core_w=config.watts_per_core_w, n_frames=int(sum(len(r.compute_s) for r in runs))),
        modes=modes,
        assumptions=(_CLOCK_NOTE[config.compute_clock] + "; "
                     "epsilon = max over x,y,z of the p90 |error|; velocity error from the VO's "
                     "quadratic fit over its last positions; energy = thread CPU time x watts_per_core_w."))
    return validate_profile(profile), runs
