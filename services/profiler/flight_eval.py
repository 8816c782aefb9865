"""Run an estimator over a recorded flight and compare it with the truth (report Sec.
VII-A: play back the recording at each knob setting; error = estimate - truth)."""
from __future__ import annotations

from typing import Literal

import msgspec
import numpy as np

from schemas.messages import QUALITY_LOST
from services.profiler.flight_replay import Flight
from services.vo.contract_vo import ContractVo, VoFrame
from services.vo.deadline import CostModel, ModelComputeClock, ThreadCpuComputeClock, WallComputeClock
from services.vo.vo_config import VoConfig, VoMode

#: what a measured compute clock reads: the wall clock or the thread's CPU time
Measure = Literal["wall", "cpu"]


class FlightResult(msgspec.Struct, kw_only=True):
    """Per-frame arrays of one run. pos_err (N, 3) [m], vel_err (N, 3) [m/s] (NaN where the
    estimate had no velocity or was LOST), compute_s (N,) [s] and cpu_s (N,) [s] on the VO's
    compute clock (wall + thread CPU time, or both the cost model's figure),
    quality (N,), deadline_met (N,) bool, n_features (N,), sigma_m (N, 3): the position
    std the estimate reported [m]."""

    pos_err: np.ndarray
    vel_err: np.ndarray
    compute_s: np.ndarray
    cpu_s: np.ndarray
    quality: np.ndarray
    deadline_met: np.ndarray
    n_features: np.ndarray
    mode_id: np.ndarray
    sigma_m: np.ndarray


class _Run:
    """One VO over one flight, frame by frame, collecting per-frame rows."""

    def __init__(self, flight: Flight, modes: dict[int, VoMode], mode_id: int, config: VoConfig | None,
                 cost_model: CostModel | None, measure: Measure = "wall") -> None:
        if not flight.frames:
            raise ValueError(f"flight {flight.name!r} has no frame with attitude and ground truth on its clock "
                             "(services/profiler/dataset_check.py lists what a data set must hold)")
        clock = (ModelComputeClock(cost_model) if cost_model is not None
                 else ThreadCpuComputeClock() if measure == "cpu" else WallComputeClock())
        self.vo = ContractVo(flight.camera, modes, config, initial_mode=mode_id,
                             initial_position_ned_m=flight.frames[0].truth_position_ned_m, clock=clock)
        self.rows: list[tuple] = []

    def step(self, f) -> None:
        c0 = self.vo.clock.cpu_s()
        est = self.vo.process(VoFrame(image=f.image, stamp_ns=f.stamp_ns, frame_seq=f.frame_seq,
                                      q_wxyz=f.q_wxyz, range_m=f.range_m))
        cpu = self.vo.clock.cpu_s() - c0
        pe = np.asarray(est.position_ned_m) - f.truth_position_ned_m
        ve = np.asarray(est.velocity_ned_mps) - f.truth_velocity_ned_mps
        if not est.has_velocity or est.quality == QUALITY_LOST:
            ve = np.full(3, np.nan)
        sigma = np.sqrt(np.asarray(est.covariance).reshape(6, 6).diagonal()[:3])
        self.rows.append((pe, ve, est.compute_time_s, cpu, est.quality, est.deadline_met, est.n_features, est.mode_id,
                          sigma))

    def result(self) -> FlightResult:
        cols = list(zip(*self.rows, strict=True))
        return FlightResult(pos_err=np.array(cols[0]), vel_err=np.array(cols[1]), compute_s=np.array(cols[2]),
                            cpu_s=np.array(cols[3]), quality=np.array(cols[4]), deadline_met=np.array(cols[5]),
                            n_features=np.array(cols[6]), mode_id=np.array(cols[7]), sigma_m=np.array(cols[8]))


def run_vo_on_flight(flight: Flight, modes: dict[int, VoMode], mode_id: int,
                     config: VoConfig | None = None, mode_schedule: dict[int, int] | None = None,
                     cost_model: CostModel | None = None) -> FlightResult:
    """VO over every frame of a flight, started at the true initial position.

    mode_schedule: {frame index: mode id} contracts issued before that frame is processed.
    cost_model: None measures the wall clock; a CostModel gives deterministic compute times.
    """
    run = _Run(flight, modes, mode_id, config, cost_model)
    for i, f in enumerate(flight.frames):
        if mode_schedule and i in mode_schedule:
            run.vo.request_mode(mode_schedule[i], f.frame_seq)
        run.step(f)
    return run.result()


def run_modes_interleaved(flight: Flight, modes: list[VoMode], config: VoConfig | None = None,
                          cost_model: CostModel | None = None, measure: Measure = "wall") -> list[FlightResult]:
    """One independent VO per mode, all fed each frame in turn, so that every mode's
    compute time is measured under the same machine load (a shared machine's load
    drifts over seconds; interleaving keeps the modes' timings comparable).
    cost_model: as in run_vo_on_flight; measure: without one, the wall clock or the
    thread's CPU time (services/vo/deadline.py)."""
    runs = [_Run(flight, {m.mode_id: m}, m.mode_id, config, cost_model, measure) for m in modes]
    for f in flight.frames:
        for run in runs:
            run.step(f)
    return [run.result() for run in runs]
