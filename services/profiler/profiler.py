"""The profiler (report Sec. VII-A, Fig. 8): replay recorded flights at every knob
setting and summarise each setting as a contract mode (DESIGN.md §5), measured as it is
used: each mode running at its own deadline.

1. Free run: every setting at run_deadline_s (just below the frame period: never binds);
   delta = the delta_quantile (p90) of its per-frame compute time.
2. At delta: every setting again, its deadline delta (the VO schedules its work within
   it, services/vo/contract_vo.py). From these frames:
   - epsilon = the largest per-flight epsilon_quantile (p95) of the per-frame |error|_inf
     (epsilon_over "flights": in every profiled flight at least 95 % of the frames are
     within epsilon; the error of odometry is per flight, an offset after a loss or the
     drift of the flight's length, so a quantile pooled over all frames, epsilon_over
     "frames", is not a 95 % bound on another flight), Fig. 9;
   - sigma = per-axis error std; the same for the velocity error (its quantile per axis);
   - breach_fraction = share of frames with compute > delta, |error|_inf > epsilon or
     LOST, counted on held-out flights (2-fold: epsilon from the even flights judged on
     the odd ones' frames and back; all frames when there is one flight);
   - energy per frame = CPU time x watts_per_core_w; power = energy / delta.
   (method "free" keeps the old way: epsilon = inf-norm of the per-axis p90 of the free run.)
3. A mode is dominated when another has both smaller delta and smaller epsilon.
"""
from __future__ import annotations

import datetime
import platform
from collections.abc import Callable
from typing import Literal

import msgspec
import numpy as np

from schemas.frames import vec3
from schemas.messages import QUALITY_LOST
from schemas.profile import ContractProfile, Knobs, Measurement, Mode, validate_profile
from services.profiler.flight_eval import FlightResult, Measure, run_modes_interleaved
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
    profile on an idle machine); "cpu" the thread's CPU time (a shared machine: what an
    idle core would take); "model" takes it from vo.cost_model (deterministic: tests).
    method: "at_delta" (module doc) or "free" (the old one). delta_quantile,
    epsilon_quantile: the quantiles that make delta and epsilon [0..1]. epsilon_over:
    "flights" (the largest per-flight quantile) or "frames" (the quantile of all frames
    pooled, the method before)."""

    knobs: list[Knobs] = msgspec.field(default_factory=default_knob_grid)
    watts_per_core_w: float = 2.5
    run_deadline_s: float = 0.045
    skip_frames: int = 3
    compute_clock: Literal["wall", "cpu", "model"] = "wall"
    method: Literal["at_delta", "free"] = "at_delta"
    delta_quantile: float = 0.9
    epsilon_quantile: float = 0.95
    epsilon_over: Literal["flights", "frames"] = "flights"
    vo: VoConfig = msgspec.field(default_factory=VoConfig)


class ModeRun(msgspec.Struct, kw_only=True):
    """All frames of all flights at one knob setting (for the plots)."""

    knobs: Knobs
    compute_s: np.ndarray
    cpu_s: np.ndarray
    pos_err: np.ndarray
    vel_err: np.ndarray
    lost: np.ndarray
    flight: np.ndarray


def _concat(knobs: Knobs, results: list[FlightResult], skip: int) -> ModeRun:
    cat = lambda name: np.concatenate([getattr(r, name)[skip:] for r in results])  # noqa: E731
    return ModeRun(knobs=knobs, compute_s=cat("compute_s"), cpu_s=cat("cpu_s"),
                   pos_err=cat("pos_err"), vel_err=cat("vel_err"), lost=cat("quality") == QUALITY_LOST,
                   flight=np.concatenate([np.full(max(len(r.compute_s) - skip, 0), j) for j, r in enumerate(results)]))


def _p90_abs(err: np.ndarray) -> np.ndarray:
    return np.nanpercentile(np.abs(err), 90, axis=0)


def summarise(run: ModeRun, mode_id: int, watts_per_core_w: float) -> Mode:
    """One Mode from a knob setting's frames (method "free": the p90 figures)."""
    delta = float(np.percentile(run.compute_s, 90))
    energy = float(np.mean(run.cpu_s)) * watts_per_core_w
    return Mode(
        id=mode_id, knobs=run.knobs, delta_s=delta,
        epsilon_m=float(np.max(_p90_abs(run.pos_err))),
        sigma_m=vec3(np.nanstd(run.pos_err, axis=0)),
        epsilon_vel_mps=float(np.max(_p90_abs(run.vel_err))),
        sigma_vel_mps=vec3(np.nanstd(run.vel_err, axis=0)),
        power_w=energy / delta, energy_per_frame_j=energy)


EpsilonOver = Literal["flights", "frames"]


def error_quantile(err: np.ndarray, flight: np.ndarray, quantile: float, over: EpsilonOver) -> np.ndarray:
    """The quantile of err along axis 0: of all frames pooled ("frames"), or the largest
    of each flight's own ("flights"); NaN frames (no estimate) left out."""
    if over == "frames":
        return np.asarray(np.nanquantile(err, quantile, axis=0))
    return np.max([np.nanquantile(err[flight == f], quantile, axis=0) for f in np.unique(flight)], axis=0)


def breach_fraction(run: ModeRun, delta_s: float, quantile: float, over: EpsilonOver = "flights") -> float:
    """Share of held-out frames breaking (delta_s, epsilon) (module doc, 2-fold)."""
    err = np.abs(run.pos_err).max(axis=1)
    broken_other = (run.compute_s > delta_s) | run.lost
    folds = [run.flight % 2 == 0, run.flight % 2 == 1]
    if not folds[1].any():
        eps = float(error_quantile(err, run.flight, quantile, over))
        return float(np.mean(broken_other | (err > eps)))
    broken = 0
    for fit, check in (folds, folds[::-1]):
        eps = float(error_quantile(err[fit], run.flight[fit], quantile, over))
        broken += int(np.count_nonzero(broken_other[check] | (err[check] > eps)))
    return broken / len(err)


def summarise_at_delta(run: ModeRun, mode_id: int, delta_s: float, config: ProfilerConfig) -> Mode:
    """One Mode from a knob setting's frames run at its own delta_s (module doc)."""
    q, over = config.epsilon_quantile, config.epsilon_over
    energy = float(np.mean(run.cpu_s)) * config.watts_per_core_w
    return Mode(
        id=mode_id, knobs=run.knobs, delta_s=delta_s,
        epsilon_m=float(error_quantile(np.abs(run.pos_err).max(axis=1), run.flight, q, over)),
        sigma_m=vec3(np.nanstd(run.pos_err, axis=0)),
        epsilon_vel_mps=float(np.max(error_quantile(np.abs(run.vel_err), run.flight, q, over))),
        sigma_vel_mps=vec3(np.nanstd(run.vel_err, axis=0)),
        power_w=energy / delta_s, energy_per_frame_j=energy,
        breach_fraction=breach_fraction(run, delta_s, q, over))


def mark_dominated(modes: list[Mode]) -> list[Mode]:
    """Copies with ``dominated`` set where another mode has smaller delta and epsilon."""
    return [msgspec.structs.replace(m, dominated=any(
        o.delta_s < m.delta_s and o.epsilon_m < m.epsilon_m for o in modes if o is not m)) for m in modes]


_CLOCK_NOTE = {
    "wall": "compute time = wall (perf_counter, frame arrival to estimate)",
    "cpu": "compute time = the VO thread's CPU time (thread_time: an idle core's; a loaded machine waits longer)",
    "model": "compute time = the VO's stage cost model (modelled, not measured)",
}


_EPS_NOTE = {
    "flights": "the largest per-flight p{q:g} of |error|_inf (in every profiled flight >= {q:g} % of "
               "the frames within it: a per-flight quantile, not a hard bound)",
    "frames": "the p{q:g} of |error|_inf over all frames pooled (a quantile, not a bound)",
}


def _assumptions(config: ProfilerConfig) -> str:
    if config.method == "free":
        return (_CLOCK_NOTE[config.compute_clock] + "; delta = its p90 at a deadline that never binds; "
                "epsilon = max over x,y,z of the p90 |error| there; velocity error from the VO's "
                "quadratic fit over its last positions; energy = thread CPU time x watts_per_core_w.")
    late = config.vo.late_share * 100
    return (_CLOCK_NOTE[config.compute_clock] + f"; delta = its p{config.delta_quantile * 100:g} at a deadline "
            f"that never binds; then each mode runs at its own delta (the VO ends its work a margin before "
            f"it, learnt online so that {late:g} % of the frames end late): epsilon = "
            + _EPS_NOTE[config.epsilon_over].format(q=config.epsilon_quantile * 100)
            + ", velocity the same per axis; breach_fraction = held-out frames (2-fold over the flights) "
            "with compute > delta, |error|_inf > epsilon or LOST; energy = CPU time at delta x watts_per_core_w.")


def _run_all(flights: list[Flight], config: ProfilerConfig, deadlines: list[float],
             progress: Callable[[str], None], what: str) -> list[ModeRun]:
    """Every knob setting (deadline deadlines[i]) over every flight, frames concatenated."""
    cost_model = config.vo.cost_model if config.compute_clock == "model" else None
    measure: Measure = "cpu" if config.compute_clock == "cpu" else "wall"
    vo_modes = [VoMode(mode_id=i, knobs=k, deadline_s=d) for i, (k, d) in enumerate(zip(config.knobs, deadlines,
                                                                                        strict=True))]
    per_flight = []
    for j, flight in enumerate(flights):
        progress(f"{what} [{j + 1}/{len(flights)}] {flight.name}: {len(flight.frames)} frames x {len(vo_modes)} modes")
        per_flight.append(run_modes_interleaved(flight, vo_modes, config.vo, cost_model, measure))
    return [_concat(k, [res[i] for res in per_flight], config.skip_frames) for i, k in enumerate(config.knobs)]


def profile_flights(flights: list[Flight], config: ProfilerConfig, name: str, dataset: str,
                    progress: Callable[[str], None] = lambda s: None) -> tuple[ContractProfile, list[ModeRun]]:
    """Run every knob setting over every flight (module doc); the profile (modes by delta)
    and the runs the modes were summarised from (at delta, or free)."""
    runs = _run_all(flights, config, [config.run_deadline_s] * len(config.knobs), progress, "free run")
    if config.method == "free":
        modes = [summarise(r, 0, config.watts_per_core_w) for r in runs]
    else:
        deltas = [float(np.quantile(r.compute_s, config.delta_quantile)) for r in runs]
        runs = _run_all(flights, config, deltas, progress, "at delta")
        modes = [summarise_at_delta(r, 0, d, config) for r, d in zip(runs, deltas, strict=True)]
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
        assumptions=_assumptions(config))
    return validate_profile(profile), runs
