"""Quaternion arithmetic on plain float tuples (w, x, y, z) for the 500 Hz inner loops.

numpy on 4-element arrays costs ~1 us per call; these hand-written Hamilton-product
formulas cost a fraction of that. Conversions to/from Euler angles (not in hot loops)
use scipy's Rotation (DESIGN.md §2). Quaternions rotate body FRD -> world NED.
"""
from __future__ import annotations

import math

from scipy.spatial.transform import Rotation

Q = tuple[float, float, float, float]
V = tuple[float, float, float]


def qmul(a: Q, b: Q) -> Q:
    """Hamilton product a * b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def qconj(q: Q) -> Q:
    return (q[0], -q[1], -q[2], -q[3])


def qnormalize(q: Q) -> Q:
    """Unit quaternion with w >= 0 (one of the two equal rotations); identity for 0."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n < 1e-12 or not math.isfinite(n):
        return (1.0, 0.0, 0.0, 0.0)
    if q[0] < 0.0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rotate(q: Q, v: V) -> V:
    """R(q) v: a body vector expressed in the world frame."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 q_vec x v; v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty,
            vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)


def rotate_inverse(q: Q, v: V) -> V:
    """R(q)^T v: a world vector expressed in the body frame."""
    return rotate(qconj(q), v)


def yaw_of(q: Q) -> float:
    """Heading of the ZYX Euler decomposition [rad]."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Q:
    """Quaternion of ZYX (yaw, pitch, roll) Euler angles, the MAVLink convention."""
    x, y, z, w = Rotation.from_euler("ZYX", [yaw_rad, pitch_rad, roll_rad]).as_quat()
    return qnormalize((float(w), float(x), float(y), float(z)))


def to_euler(q: Q) -> V:
    """(roll, pitch, yaw) [rad] of a quaternion, ZYX convention."""
    yaw, pitch, roll = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_euler("ZYX")
    return (float(roll), float(pitch), float(yaw))


def level_with_yaw(yaw_rad: float) -> Q:
    """Level attitude with the given heading (rotation about NED z)."""
    return (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))
