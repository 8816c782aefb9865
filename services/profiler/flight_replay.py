"""Frames of a recorded flight paired with the sensor data the VO needs and the truth.

For each CameraFrame: the newest AttitudeSample and RangeSample stamped at or before it,
and the GroundTruth nearest in time (profiling compares the estimate with it).
"""
from __future__ import annotations

import bisect
import math
from pathlib import Path

import msgspec
import numpy as np

from schemas.image import frame_to_image
from schemas.messages import AttitudeSample, CameraFrame, CameraInfo, GroundTruth, RangeSample
from services.profiler.dataset import read_records


class ReplayFrame(msgspec.Struct, kw_only=True):
    """One frame of a flight. image (H, W) uint8; truth position/velocity NED [m], [m/s]."""

    stamp_ns: int
    frame_seq: int
    image: np.ndarray
    q_wxyz: tuple[float, float, float, float]
    range_m: float
    truth_position_ned_m: np.ndarray
    truth_velocity_ned_mps: np.ndarray


class Flight(msgspec.Struct, kw_only=True):
    name: str
    camera: CameraInfo
    frames: list[ReplayFrame]


def _latest(stamps: list[int], items: list, t: int):
    i = bisect.bisect_right(stamps, t) - 1
    return items[i] if i >= 0 else None


def _nearest(stamps: list[int], items: list, t: int):
    i = bisect.bisect_left(stamps, t)
    best = min((j for j in (i - 1, i) if 0 <= j < len(items)), key=lambda j: abs(stamps[j] - t), default=None)
    return None if best is None else items[best]


def load_flight(path: str | Path) -> Flight:
    """Read a data set file into frames with their attitude, range and truth."""
    frames: list[CameraFrame] = []
    att: list[AttitudeSample] = []
    rng: list[RangeSample] = []
    truth: list[GroundTruth] = []
    info: CameraInfo | None = None
    for _, msg in read_records(path):
        if isinstance(msg, CameraFrame):
            frames.append(msg)
        elif isinstance(msg, AttitudeSample):
            att.append(msg)
        elif isinstance(msg, RangeSample):
            rng.append(msg)
        elif isinstance(msg, GroundTruth):
            truth.append(msg)
        elif isinstance(msg, CameraInfo):
            info = msg
    if info is None:
        raise ValueError(f"{path}: data set has no CameraInfo")
    for seq in (att, rng, truth):
        seq.sort(key=lambda x: x.stamp_ns)
    a_t, r_t, g_t = ([x.stamp_ns for x in s] for s in (att, rng, truth))
    out = []
    for f in sorted(frames, key=lambda x: x.stamp_ns):
        a, r, g = _latest(a_t, att, f.stamp_ns), _latest(r_t, rng, f.stamp_ns), _nearest(g_t, truth, f.stamp_ns)
        if a is None or g is None:
            continue
        image = frame_to_image(f)
        out.append(ReplayFrame(
            stamp_ns=f.stamp_ns, frame_seq=f.seq, image=image, q_wxyz=a.q_wxyz,
            range_m=r.distance_m if r is not None else math.nan,
            truth_position_ned_m=np.asarray(g.position_ned_m), truth_velocity_ned_mps=np.asarray(g.velocity_ned_mps)))
    return Flight(name=Path(path).stem, camera=info, frames=out)
