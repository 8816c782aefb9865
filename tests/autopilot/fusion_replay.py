"""Fusion's inputs of a firmware flight, recorded on the bus with their arrival instants, and
replayed into services.fusion.core.FusionCore with any config: how a fusion config was
profiled on a firmware's own telemetry (deploy/autopilots/<autopilot>/fusion.toml; issue 17
item 7). The counters of interest: ``reinit`` (re-initialisations), ``fused_range`` against
``gate_reject_range`` (+ the range drops ``range_low_quality`` / ``range_tilt``).
"""
from __future__ import annotations

import pickle
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from schemas.messages import AttitudeSample, GroundTruth, ImuSample, RangeSample, StateEstimate, VoEstimate
from schemas.profile import load_profile
from services.fusion.config import FusionConfig
from services.fusion.core import FusionCore

INPUTS = (ImuSample, AttitudeSample, RangeSample, VoEstimate)
RECORDED = (*INPUTS, GroundTruth)   # the truth too: the estimate's error of a replay
RANGE_REJECTS = ("gate_reject_range", "range_low_quality", "range_tilt")


class InputRecorder:
    """Every fusion input (and sim/truth) on the bus as (arrival monotonic ns, message)."""

    def __init__(self, bus: Any) -> None:
        self.rows: list[tuple[int, Any]] = []
        self._lock = threading.Lock()
        for kind in RECORDED:
            bus.subscribe(kind, self._on)

    def _on(self, msg: Any) -> None:
        with self._lock:
            self.rows.append((time.monotonic_ns(), msg))

    def save(self, path: Path) -> None:
        with self._lock:
            path.write_bytes(pickle.dumps(sorted(self.rows, key=lambda r: r[0])))


def range_acceptance(counts: dict[str, int]) -> float:
    """Range readings fused / range readings that were valid measurements (NaN: none)."""
    fused = counts.get("fused_range", 0)
    total = fused + sum(counts.get(k, 0) for k in RANGE_REJECTS)
    return fused / total if total else float("nan")


def replay(rows: list[tuple[int, Any]], cfg: FusionConfig) -> tuple[dict[str, int], list[StateEstimate]]:
    """The recorded inputs through a fresh FusionCore in arrival order; its counters and the
    frame estimates it published."""
    core = FusionCore(cfg, load_profile(cfg.profile))
    last, frames = 0, []
    for arrival, msg in rows:
        if isinstance(msg, ImuSample):
            frames += core.on_imu(msg)
        elif isinstance(msg, AttitudeSample):
            core.on_attitude(msg)
        elif isinstance(msg, RangeSample):
            frames += core.on_range(msg)
        elif isinstance(msg, VoEstimate):
            frames += core.on_vo(msg)
        last = arrival
    return core.status(last).counts, frames


def estimate_rms_m(frames: list[StateEstimate], truth: list[GroundTruth]) -> float:
    """3D rms of the frame estimates against the truth interpolated at their stamps [m]."""
    ts = np.array([g.stamp_ns for g in truth], dtype=float)
    inside = [f for f in frames if ts[0] <= f.stamp_ns <= ts[-1]]
    if not inside:
        return float("nan")
    t = np.array([f.stamp_ns for f in inside], dtype=float)
    true_p = np.column_stack([np.interp(t, ts, [g.position_ned_m[i] for g in truth]) for i in range(3)])
    d = np.array([f.position_ned_m for f in inside]) - true_p
    return float(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))


def load_rows(path: Path) -> list[tuple[int, Any]]:
    return pickle.loads(path.read_bytes())
