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

from schemas.messages import AttitudeSample, ImuSample, RangeSample, VoEstimate
from schemas.profile import load_profile
from services.fusion.config import FusionConfig
from services.fusion.core import FusionCore

INPUTS = (ImuSample, AttitudeSample, RangeSample, VoEstimate)
RANGE_REJECTS = ("gate_reject_range", "range_low_quality", "range_tilt")


class InputRecorder:
    """Every fusion input on the bus as (arrival monotonic ns, message)."""

    def __init__(self, bus: Any) -> None:
        self.rows: list[tuple[int, Any]] = []
        self._lock = threading.Lock()
        for kind in INPUTS:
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


def replay(rows: list[tuple[int, Any]], cfg: FusionConfig) -> dict[str, int]:
    """The recorded inputs through a fresh FusionCore in arrival order; its counters."""
    core = FusionCore(cfg, load_profile(cfg.profile))
    last = 0
    for arrival, msg in rows:
        if isinstance(msg, ImuSample):
            core.on_imu(msg)
        elif isinstance(msg, AttitudeSample):
            core.on_attitude(msg)
        elif isinstance(msg, RangeSample):
            core.on_range(msg)
        elif isinstance(msg, VoEstimate):
            core.on_vo(msg)
        last = arrival
    return core.status(last).counts


def load_rows(path: Path) -> list[tuple[int, Any]]:
    return pickle.loads(path.read_bytes())
