"""What a profiling data set must hold, checked before `profile` runs: on one clock,
camera frames with their CameraInfo, the autopilot attitude, the range finder and the
ground truth (motion capture, an autopilot log, or the sim). A missing stream is named in
the error, with what provides it, instead of failing somewhere inside the replay."""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import msgspec

from schemas import messages as m
from services.profiler.dataset import read_records

#: required stream -> (message type, what provides it)
REQUIRED: dict[str, tuple[type, str]] = {
    "camera frames": (m.CameraFrame, "`contractflight camera` (a video or a camera) + `record`"),
    "CameraInfo": (m.CameraInfo, "`contractflight camera calibrate` + the camera node"),
    "attitude": (m.AttitudeSample, "the bridge (fcu/attitude) while recording"),
    "ground truth": (m.GroundTruth, "motion capture or an autopilot log imported on the data set's clock"),
}
#: optional stream -> (message type, what happens without it)
OPTIONAL: dict[str, tuple[type, str]] = {
    "range": (m.RangeSample, "the VO's height is then held from its first map (DEGRADED)"),
}


class DatasetSummary(msgspec.Struct, frozen=True):
    """Per-stream message counts of one data set, and the streams it lacks."""

    path: str
    counts: dict[str, int]
    missing: list[str]
    warnings: list[str]


class MissingStreams(ValueError):
    """A data set lacks a stream `profile` needs (the message names which and why)."""


def summarize(path: str | Path) -> DatasetSummary:
    """Count the streams of a data set (one pass over its records)."""
    by_type = Counter(type(msg) for _, msg in read_records(path))
    streams = {**REQUIRED, **OPTIONAL}
    counts = {name: by_type.get(t, 0) for name, (t, _) in streams.items()}
    missing = [f"{name} (from {how})" for name, (_, how) in REQUIRED.items() if counts[name] == 0]
    warnings = [f"no {name}: {what}" for name, (_, what) in OPTIONAL.items() if counts[name] == 0]
    return DatasetSummary(path=str(path), counts=counts, missing=missing, warnings=warnings)


def require_streams(path: str | Path) -> DatasetSummary:
    """The summary, or MissingStreams naming every required stream the data set lacks."""
    s = summarize(path)
    if s.missing:
        raise MissingStreams(f"{path}: the data set has no " + "; no ".join(s.missing)
                             + f" (it holds {', '.join(f'{k} x{v}' for k, v in s.counts.items() if v) or 'nothing'})")
    return s
