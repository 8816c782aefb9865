"""The truth of PX4's clock in px4-hil lockstep, against which the bridge's telemetry stamps
are measured (issue 17: "stamp error p99 <= 5 ms against PX4's clock").

In lockstep PX4's clock is the time_usec of the HIL_SENSOR frames our sim sends, and a
sensor sample PX4 stamps T describes the physics of the frame with time_usec T. So the true
stack instant of PX4 time T is the instant the sim handed that frame to the socket: the sim's
frame log (services/sim/px4_lockstep.py, ``frame_log_path``), on the same monotonic clock
as the stack; between frames it is interpolated.

The bridge publishes ``fcu/imu`` with its mapping of HIGHRES_IMU.time_usec onto the stack
clock; the remote time of each published sample is read back from the bridge's .tlog (the
same HIGHRES_IMU, matched by its six float32 values, which the bridge copies unchanged).
Stamp error of a sample = its bus stamp - the true instant of its time_usec.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from schemas.messages import ImuSample

ImuKey = tuple[float, float, float, float, float, float]


def frame_clock(frame_log: Path) -> tuple[np.ndarray, np.ndarray]:
    """(time_usec, sent_ns) of the frames of the last PX4 connection in the sim's frame log."""
    with frame_log.open() as f:
        rows = [(int(r["connection"]), int(r["time_usec"]), int(r["sent_ns"])) for r in csv.DictReader(f)]
    last = rows[-1][0]
    t_us = np.array([r[1] for r in rows if r[0] == last], dtype=np.int64)
    sent = np.array([r[2] for r in rows if r[0] == last], dtype=np.int64)
    return t_us, sent


def tlog_imu_times(tlog: Path, system_id: int) -> dict[ImuKey, int]:
    """HIGHRES_IMU of the autopilot ``system_id`` in a .tlog: its six values -> time_usec."""
    log = mavutil.mavlink_connection(str(tlog), notimestamps=False)
    out: dict[ImuKey, int] = {}
    while (m := log.recv_match(type="HIGHRES_IMU")) is not None:
        if m.get_srcSystem() == system_id:
            out[(m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro)] = int(m.time_usec)
    return out


def imu_stamp_errors_s(samples: list[ImuSample], remote_us: dict[ImuKey, int],
                       frames: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Bus stamp - true instant [s] of every published IMU sample found in the tlog and
    inside the frame log's time span (module doc)."""
    t_us, sent_ns = frames
    errors = []
    for s in samples:
        r = remote_us.get((*s.accel_mps2, *s.gyro_radps))
        if r is None or not t_us[0] <= r <= t_us[-1]:
            continue
        true_ns = float(np.interp(r, t_us, sent_ns))
        errors.append((s.stamp_ns - true_ns) * 1e-9)
    return np.array(errors)
