"""Pose logs on their own clock: what an autopilot log or a motion-capture export holds
for profiling (attitude, position, velocity, range), read into one PoseLog.

Readers (by file suffix, ``read_pose_log``):

- ArduPilot DataFlash ``.bin`` (pymavlink's DFReader): ATT (Roll, Pitch, Yaw [deg]:
  body FRD -> NED, ZYX Euler), XKF1 core 0 or NKF1 (PN, PE, PD [m], VN, VE, VD [m/s]:
  the EKF's local NED), RFND (Dist [m]); TimeUS [us since boot] is the log's clock.
- PX4 ULog ``.ulg`` (pyulog, the ``ulog`` extra): vehicle_attitude.q (w, x, y, z; FRD ->
  NED), vehicle_local_position x, y, z, vx, vy, vz, distance_sensor.current_distance;
  ``timestamp`` [us since boot].
- Pose CSV ``.csv`` (a motion-capture export): header t_s, x_m, y_m, z_m, qw, qx, qy, qz;
  world_frame "ned", or "zup_xnorth" (x north, y west, z up; the rigid body defined x
  forward, y left, z up): p_ned = D p, R_ned_frd = D R D with D = diag(1, -1, -1).
- A recording ``.mcap`` of the mocap node (services/mocap: VoEstimate source "mocap" on
  vo/estimate): positions and velocities on the stack clock, no attitude.

Velocity, where a log has none, is the central difference of the positions.
"""
from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path

import msgspec
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from schemas.messages import VoEstimate

_D = np.diag([1.0, -1.0, -1.0])


class PoseLog(msgspec.Struct, kw_only=True):
    """A log on its own clock. t_s (N,) [s] of the poses; position_ned_m, velocity_ned_mps
    (N, 3) [m], [m/s] (NaN rows: no position); att_t_s (M,) [s] and q_wxyz (M, 4) body FRD
    -> NED (M = 0: no attitude); range_t_s (K,) [s], range_m (K,) [m]. kind: what it is."""

    kind: str
    t_s: np.ndarray
    position_ned_m: np.ndarray
    velocity_ned_mps: np.ndarray
    att_t_s: np.ndarray
    q_wxyz: np.ndarray
    range_t_s: np.ndarray = msgspec.field(default_factory=lambda: np.zeros(0))
    range_m: np.ndarray = msgspec.field(default_factory=lambda: np.zeros(0))

    def has_attitude(self) -> bool:
        return len(self.att_t_s) >= 2

    def attitude_at(self, t_s: np.ndarray) -> Rotation:
        """Slerp of the attitude at t_s (clamped to the log's span)."""
        q = self.q_wxyz
        slerp = Slerp(self.att_t_s, Rotation.from_quat(np.c_[q[:, 1:], q[:, :1]]))
        return slerp(np.clip(t_s, self.att_t_s[0], self.att_t_s[-1]))

    def position_at(self, t_s: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t_s, self.t_s, self.position_ned_m[:, i]) for i in range(3)], axis=1)

    def velocity_at(self, t_s: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t_s, self.t_s, self.velocity_ned_mps[:, i]) for i in range(3)], axis=1)


class PoseLogError(ValueError):
    """A log that cannot be read or lacks what is asked of it (the message says which)."""


def _velocity(t_s: np.ndarray, p: np.ndarray) -> np.ndarray:
    if len(t_s) < 2:
        return np.zeros_like(p)
    return np.gradient(p, t_s, axis=0)


def _q_wxyz(rot: Rotation) -> np.ndarray:
    q = rot.as_quat()
    return np.c_[q[:, 3:], q[:, :3]]


def _sorted(t: np.ndarray, *cols: np.ndarray) -> list[np.ndarray]:
    """Sorted by t, duplicate stamps dropped."""
    t, idx = np.unique(t, return_index=True)
    return [t, *(c[idx] for c in cols)]


def _log(kind: str, t: np.ndarray, p: np.ndarray, v: np.ndarray | None, att_t: np.ndarray, q: np.ndarray,
         rng_t: np.ndarray, rng: np.ndarray) -> PoseLog:
    t, p, *rest = _sorted(t, p, *([] if v is None else [v]))
    att_t, q = _sorted(att_t, q)
    rng_t, rng = _sorted(rng_t, rng)
    return PoseLog(kind=kind, t_s=t, position_ned_m=p, velocity_ned_mps=rest[0] if rest else _velocity(t, p),
                   att_t_s=att_t, q_wxyz=q, range_t_s=rng_t, range_m=rng)


def read_dataflash(path: str | Path) -> PoseLog:
    """An ArduPilot DataFlash .bin log (module doc)."""
    from pymavlink import DFReader

    log = DFReader.DFReader_binary(str(path), zero_time_base=True)
    rows: dict[str, list[list[float]]] = {"ATT": [], "EKF": [], "RFND": []}
    while (msg := log.recv_match(type=["ATT", "XKF1", "NKF1", "RFND"])) is not None:
        name, t = msg.get_type(), msg.TimeUS * 1e-6
        if name == "ATT":
            rows["ATT"].append([t, msg.Roll, msg.Pitch, msg.Yaw])
        elif name == "RFND":
            rows["RFND"].append([t, msg.Dist])
        elif getattr(msg, "C", 0) == 0:
            rows["EKF"].append([t, msg.PN, msg.PE, msg.PD, msg.VN, msg.VE, msg.VD])
    if not rows["ATT"] or not rows["EKF"]:
        raise PoseLogError(f"{path}: a DataFlash log needs ATT and XKF1/NKF1 messages "
                           f"(has ATT x{len(rows['ATT'])}, XKF1/NKF1 x{len(rows['EKF'])})")
    att, ekf = np.array(rows["ATT"]), np.array(rows["EKF"])
    rfnd = np.array(rows["RFND"]).reshape(-1, 2)
    q = _q_wxyz(Rotation.from_euler("ZYX", att[:, [3, 2, 1]], degrees=True))
    return _log("ArduPilot DataFlash log", ekf[:, 0], ekf[:, 1:4], ekf[:, 4:7], att[:, 0], q, rfnd[:, 0], rfnd[:, 1])


def read_ulog(path: str | Path) -> PoseLog:
    """A PX4 ULog .ulg log (module doc)."""
    try:
        from pyulog import ULog
    except ImportError:
        raise PoseLogError("reading .ulg needs pyulog: pip install 'contractflight[ulog]'") from None
    topics = ["vehicle_attitude", "vehicle_local_position", "distance_sensor"]
    data = {d.name: d.data for d in ULog(str(path), topics).data_list if d.multi_id == 0}
    if "vehicle_attitude" not in data or "vehicle_local_position" not in data:
        raise PoseLogError(f"{path}: a ULog needs vehicle_attitude and vehicle_local_position (has {sorted(data)})")
    a, lp = data["vehicle_attitude"], data["vehicle_local_position"]
    col = lambda d, *names: np.stack([np.asarray(d[n], float) for n in names], axis=1)  # noqa: E731
    ds = data.get("distance_sensor", {"timestamp": np.zeros(0), "current_distance": np.zeros(0)})
    return _log("PX4 ULog", lp["timestamp"] * 1e-6, col(lp, "x", "y", "z"), col(lp, "vx", "vy", "vz"),
                a["timestamp"] * 1e-6, col(a, "q[0]", "q[1]", "q[2]", "q[3]"),
                np.asarray(ds["timestamp"]) * 1e-6, np.asarray(ds["current_distance"], float))


CSV_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz")


def read_pose_csv(path: str | Path, world_frame: str = "ned") -> PoseLog:
    """A motion-capture pose export (module doc: columns CSV_COLUMNS, world_frame)."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise PoseLogError(f"{path}: the pose CSV lacks the columns {', '.join(missing)} "
                               f"(needs {', '.join(CSV_COLUMNS)})")
        a = np.array([[float(r[c]) for c in CSV_COLUMNS] for r in reader]).reshape(-1, len(CSV_COLUMNS))
    a = a[np.all(np.isfinite(a), axis=1)]  # occluded rows
    t, p, q = a[:, 0], a[:, 1:4], a[:, 4:8] / np.linalg.norm(a[:, 4:8], axis=1, keepdims=True)
    if world_frame == "zup_xnorth":
        rot = Rotation.from_quat(np.c_[q[:, 1:], q[:, :1]])
        p, q = p @ _D, _q_wxyz(Rotation.from_matrix(_D @ rot.as_matrix() @ _D))
    elif world_frame != "ned":
        raise PoseLogError(f"world_frame {world_frame!r}: 'ned' or 'zup_xnorth'")
    return _log("motion-capture pose CSV", t, p, None, t, q, np.zeros(0), np.zeros(0))


def read_mocap_recording(path: str | Path) -> PoseLog:
    """The mocap node's estimates in a recording (on the stack clock; no attitude)."""
    from services.profiler.dataset import read_records

    est = [m for _, m in read_records(path) if isinstance(m, VoEstimate) and m.source == "mocap"]
    if not est:
        raise PoseLogError(f"{path}: no motion-capture estimate (vo/estimate with source 'mocap') in the recording")
    t = np.array([e.stamp_ns * 1e-9 for e in est])
    return _log("motion capture recorded on the stack clock", t, np.array([e.position_ned_m for e in est]),
                np.array([e.velocity_ned_mps for e in est]), np.zeros(0), np.zeros((0, 4)), np.zeros(0), np.zeros(0))


READERS: dict[str, Callable[[Path], PoseLog]] = {
    ".bin": read_dataflash, ".ulg": read_ulog, ".csv": read_pose_csv, ".mcap": read_mocap_recording}


def read_pose_log(path: str | Path, world_frame: str = "ned") -> PoseLog:
    """The pose log of a file, by its suffix (READERS)."""
    path = Path(path)
    if not path.exists():
        raise PoseLogError(f"{path}: no such log")
    suffix = path.suffix.lower()
    if suffix not in READERS:
        raise PoseLogError(f"{path}: unknown log type (one of {', '.join(READERS)})")
    return read_pose_csv(path, world_frame) if suffix == ".csv" else READERS[suffix](path)
