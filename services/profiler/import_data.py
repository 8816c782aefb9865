"""Build a profiling data set (services/profiler/dataset.py) from what a user has:

- a video file + its calibration + an autopilot log (pose_log.py): the frames, and the
  log's attitude, range and position (the truth, or a separate truth log); the data set's
  clock is the log's. The video's offset is found by cross-correlating the image motion
  measured in the video with the one the log predicts (image_motion.py, clock_align.py);
- a recording of the live stack (`contractflight record`: frames, attitude, range on the
  stack clock) + a truth log: the truth's offset is found by cross-correlating its body
  rates with the recording's attitude (a mocap node recording is on the stack clock
  already: offset 0, nothing to search).

A truth log with an attitude is checked against the data set's attitude once aligned:
the median tilt difference (the angle between the two body z axes: free of any yaw
offset between the mocap's and the autopilot's north) must be below max_tilt_diff_deg.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import msgspec
import numpy as np
from scipy.spatial.transform import Rotation

from schemas.frames import vec3
from schemas.image import image_to_frame
from schemas.messages import AttitudeSample, CameraFrame, CameraInfo, GroundTruth, Message, RangeSample
from services.profiler.clock_align import AlignConfig, AmbiguousOffset, ClockOffset, body_rates, find_offset
from services.profiler.dataset import DatasetWriter, read_records
from services.profiler.image_motion import measured_flow, predicted_flow
from services.profiler.pose_log import PoseLog, PoseLogError


class ImportConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """align: the offset search; grid_s: step of the log-side signals [s];
    margin_s: log data kept before the first / after the last frame [s];
    max_tilt_diff_deg: largest median tilt difference of an aligned truth [deg]."""

    align: AlignConfig = AlignConfig()
    grid_s: float = 0.01
    margin_s: float = 1.0
    max_tilt_diff_deg: float = 3.0


class ImportReport(msgspec.Struct, kw_only=True):
    """What an import found: the offsets (None: not searched, with the reason in notes),
    the frames written and notes for the user."""

    frames: int
    video_offset: ClockOffset | None = None
    truth_offset: ClockOffset | None = None
    tilt_diff_deg: float | None = None
    notes: list[str] = msgspec.field(default_factory=list)


def read_video(path: str | Path) -> tuple[list[np.ndarray], float]:
    """Gray frames of a video file and its frame period [s] (from the container's fps)."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise PoseLogError(f"{path}: cannot open the video")
    fps = cap.get(cv2.CAP_PROP_FPS)
    images = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        images.append(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img)
    cap.release()
    if len(images) < 3 or not fps > 0:
        raise PoseLogError(f"{path}: {len(images)} frames at {fps} fps: not a usable video")
    return images, 1.0 / fps


def _span(log: PoseLog) -> tuple[float, float]:
    return max(log.t_s[0], log.att_t_s[0]), min(log.t_s[-1], log.att_t_s[-1])


def video_offset(images: list[np.ndarray], period_s: float, camera: CameraInfo, log: PoseLog,
                 config: ImportConfig) -> ClockOffset:
    """t_log = t_video + offset (t_video = k * period_s), from the image motion (module doc)."""
    if not log.has_attitude():
        raise PoseLogError(f"{log.kind}: aligning a video needs the log's attitude")
    t_v = np.arange(len(images)) * period_s
    t_m, flow = measured_flow(images, t_v)
    lo, hi = _span(log)
    grid = np.arange(lo, hi - period_s, config.grid_s)
    pred = predicted_flow(log, camera, grid, period_s)
    ok = np.all(np.isfinite(pred), axis=1)
    return find_offset(t_m, flow, grid[ok] + period_s / 2, pred[ok],
                       "image motion: the video's against the log's prediction", config.align)


def _rates_on_grid(rot_at, lo: float, hi: float, step_s: float) -> tuple[np.ndarray, np.ndarray]:
    grid = np.arange(lo, hi, step_s)
    return body_rates(grid, rot_at(grid))


def truth_offset(att_t_s: np.ndarray, att: Rotation, truth: PoseLog, config: ImportConfig) -> ClockOffset:
    """t_truth = t_dataset + offset, from the body rates of both attitudes (module doc)."""
    step = float(np.median(np.diff(att_t_s)))
    t_ref, w_ref = body_rates(att_t_s, att)
    t_o, w_o = _rates_on_grid(truth.attitude_at, truth.att_t_s[0], truth.att_t_s[-1], step)
    return find_offset(t_ref, w_ref, t_o, w_o, "body rates: the truth's against the data set's attitude",
                       config.align)


def tilt_difference_deg(a: Rotation, b: Rotation) -> float:
    """Median angle between the body z axes of two attitude series [deg]."""
    za, zb = a.apply([0.0, 0.0, 1.0]), b.apply([0.0, 0.0, 1.0])
    return float(np.degrees(np.median(np.arccos(np.clip(np.sum(za * zb, axis=1), -1.0, 1.0)))))


def truth_messages(truth: PoseLog, offset_s: float, t_s: np.ndarray, attitude_at) -> list[GroundTruth]:
    """GroundTruth at the data set's instants t_s (the frames'), the truth interpolated
    at t_s + offset_s (linear in position and velocity, slerp in attitude: a log's poses
    come at their own rate, 10-100 Hz, and the nearest one can be 2 cm away at 1 m/s);
    the attitude from ``attitude_at`` (on the data set's clock) where the truth has none.
    Instants outside the truth's span get no message."""
    t_t = t_s + offset_s
    keep = (t_t >= truth.t_s[0]) & (t_t <= truth.t_s[-1])
    t_s, t_t = t_s[keep], t_t[keep]
    rot = truth.attitude_at(t_t) if truth.has_attitude() else attitude_at(t_s)
    q = rot.as_quat()
    return [GroundTruth(seq=i, stamp_ns=int(round(ti * 1e9)), position_ned_m=vec3(p), velocity_ned_mps=vec3(v),
                        q_wxyz=(float(qi[3]), float(qi[0]), float(qi[1]), float(qi[2])))
            for i, (ti, p, v, qi) in enumerate(zip(t_s, truth.position_at(t_t), truth.velocity_at(t_t), q,
                                                   strict=True))]


def _write(out: str | Path, messages: list[tuple[str, Message]]) -> None:
    """All messages in stamp order (CameraInfo first) to a new data set."""
    messages.sort(key=lambda tm: (not isinstance(tm[1], CameraInfo), tm[1].stamp_ns))
    with DatasetWriter(out) as w:
        for topic, msg in messages:
            w.write(topic, msg)


def _log_messages(log: PoseLog, lo_s: float, hi_s: float) -> list[tuple[str, Message]]:
    """The log's attitude and range within [lo_s, hi_s] on its own clock."""
    ka = (log.att_t_s >= lo_s) & (log.att_t_s <= hi_s)
    kr = (log.range_t_s >= lo_s) & (log.range_t_s <= hi_s)
    out: list[tuple[str, Message]] = [
        ("fcu/attitude", AttitudeSample(seq=i, stamp_ns=int(round(t * 1e9)),
                                        q_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3]))))
        for i, (t, q) in enumerate(zip(log.att_t_s[ka], log.q_wxyz[ka], strict=True))]
    out += [("fcu/range", RangeSample(seq=i, stamp_ns=int(round(t * 1e9)), distance_m=float(r)))
            for i, (t, r) in enumerate(zip(log.range_t_s[kr], log.range_m[kr], strict=True))]
    return out


def _checked_truth(att_t_s: np.ndarray, att: Rotation, truth: PoseLog | None, given_offset_s: float | None,
                   config: ImportConfig, report: ImportReport) -> float:
    """The truth's offset against the data set's attitude (given, searched, or 0 for a
    stack-clock recording), its tilt check recorded in the report."""
    if truth is None or given_offset_s is not None:
        report.notes.append("truth offset given by hand" if given_offset_s is not None else "truth: the log itself")
        return given_offset_s or 0.0
    if not truth.has_attitude():
        report.notes.append(f"truth: {truth.kind}: no attitude, taken as on the data set's clock (offset 0)")
        return 0.0
    report.truth_offset = off = truth_offset(att_t_s, att, truth, config)
    tilt = tilt_difference_deg(att, truth.attitude_at(att_t_s + off.offset_s))
    report.tilt_diff_deg = tilt
    if tilt > config.max_tilt_diff_deg:
        raise AmbiguousOffset(f"{off.describe()}, but the aligned attitudes differ by {tilt:.1f} deg of tilt "
                              f"(> {config.max_tilt_diff_deg}): not the same motion")
    return off.offset_s


def import_video(video: str | Path, camera: CameraInfo, log: PoseLog, out: str | Path,
                 truth: PoseLog | None = None, offset_s: float | None = None, truth_offset_s: float | None = None,
                 config: ImportConfig | None = None) -> ImportReport:
    """A data set from a video + calibration + autopilot log [+ truth log] (module doc)."""
    cfg = config or ImportConfig()
    images, period = read_video(video)
    report = ImportReport(frames=len(images))
    if offset_s is None:
        report.video_offset = video_offset(images, period, camera, log, cfg)
        offset_s = report.video_offset.offset_s
    else:
        report.notes.append("video offset given by hand")
    t_frames = offset_s + np.arange(len(images)) * period
    lo, hi = t_frames[0] - cfg.margin_s, t_frames[-1] + cfg.margin_s
    att_t = log.att_t_s[(log.att_t_s >= lo) & (log.att_t_s <= hi)]
    t_off = _checked_truth(att_t, log.attitude_at(att_t), truth, truth_offset_s, cfg, report)
    messages: list[tuple[str, Message]] = [("camera/info", camera)] + _log_messages(log, lo, hi)
    messages += [("sim/truth", g) for g in truth_messages(truth or log, t_off, t_frames, log.attitude_at)]
    messages += [("camera/frame", image_to_frame(img, seq=k, stamp_ns=int(round(t * 1e9))))
                 for k, (img, t) in enumerate(zip(images, t_frames, strict=True))]
    _write(out, messages)
    return report


def import_truth(recording: str | Path, truth: PoseLog, out: str | Path, truth_offset_s: float | None = None,
                 config: ImportConfig | None = None) -> ImportReport:
    """A recording of the live stack + the truth aligned to it (module doc)."""
    cfg = config or ImportConfig()
    records = list(read_records(recording))
    att = sorted((m for _, m in records if isinstance(m, AttitudeSample)), key=lambda a: a.stamp_ns)
    if len(att) < 2:
        raise PoseLogError(f"{recording}: the recording has no attitude (fcu/attitude) to align the truth with")
    att_t = np.array([a.stamp_ns * 1e-9 for a in att])
    q = np.array([a.q_wxyz for a in att])
    rec_att = PoseLog(kind="recording", t_s=att_t, position_ned_m=np.zeros((len(att), 3)),
                      velocity_ned_mps=np.zeros((len(att), 3)), att_t_s=att_t, q_wxyz=q)
    report = ImportReport(frames=sum(1 for _, m in records if isinstance(m, CameraFrame)))
    t_off = _checked_truth(att_t, rec_att.attitude_at(att_t), truth, truth_offset_s, cfg, report)
    kept: list[tuple[str, Message]] = [(k, m) for k, m in records if not isinstance(m, GroundTruth)]
    t_frames = np.array(sorted(m.stamp_ns for _, m in records if isinstance(m, CameraFrame))) * 1e-9
    kept += [("sim/truth", g) for g in truth_messages(truth, t_off, t_frames, rec_att.attitude_at)]
    _write(out, kept)
    return report
