"""Frames and attitude: the one quaternion module of the stack (DESIGN.md §2).

The convention of schemas/messages.py, here and everywhere: a unit quaternion
``q = (w, x, y, z)`` (Hamilton product, scalar first) rotates body FRD -> world NED,
``v_ned = R(q) v_frd``; Euler angles are the aerospace ZYX sequence (yaw about NED z,
then pitch, then roll), the MAVLink convention. ``R(q)`` equals scipy's
``Rotation.from_quat([x, y, z, w]).as_matrix()``.

Two kinds of functions:

- on plain float tuples (``qmul``, ``rotate``, ``from_euler``, ...) for the 500 Hz inner
  loops of the sim: numpy on 4-element arrays costs ~1 us per call, scipy's Rotation
  ~10-20 us; these closed forms cost a fraction of that;
- on arrays (``quat_to_matrix``): one quaternion (4,) -> (3, 3), or a batch (N, 4) ->
  (N, 3, 3), for the VO, fusion and camera renderer.
"""
from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

Q = tuple[float, float, float, float]
V = tuple[float, float, float]

IDENTITY: Q = (1.0, 0.0, 0.0, 0.0)


def qmul(a: Q, b: Q) -> Q:
    """Hamilton product a * b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def qconj(q: Q) -> Q:
    """Conjugate: the inverse rotation of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def qnormalize(q: Q) -> Q:
    """Unit quaternion with w >= 0 (one of the two equal rotations); identity for 0 or non-finite."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n < 1e-12 or not math.isfinite(n):
        return IDENTITY
    if q[0] < 0.0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rotate(q: Q, v: V) -> V:
    """R(q) v: a body vector expressed in the world frame (unit q)."""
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
    """R(q)^T v: a world vector expressed in the body frame (unit q)."""
    return rotate(qconj(q), v)


def from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Q:
    """Unit quaternion (w >= 0) of ZYX Euler angles: q = q_z(yaw) q_y(pitch) q_x(roll)."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return qnormalize((cr * cp * cy + sr * sp * sy,
                       sr * cp * cy - cr * sp * sy,
                       cr * sp * cy + sr * cp * sy,
                       cr * cp * sy - sr * sp * cy))


def to_euler(q: Q) -> V:
    """(roll, pitch, yaw) [rad] of a quaternion, ZYX; pitch in [-pi/2, pi/2] (normalised here)."""
    w, x, y, z = qnormalize(q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def yaw_of(q: Q) -> float:
    """Heading of the ZYX Euler decomposition [rad] (unit q)."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def level_with_yaw(yaw_rad: float) -> Q:
    """Level attitude with the given heading (rotation about NED z)."""
    return (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))


def quat_to_matrix(q_wxyz: np.ndarray | Q) -> np.ndarray:
    """R(q), body -> NED: (4,) -> (3, 3) or (N, 4) -> (N, 3, 3); q need not be unit.

    R = I + s [[-(y²+z²), xy-wz, xz+wy], [xy+wz, -(x²+z²), yz-wx], [xz-wy, yz+wx, -(x²+y²)]]
    with s = 2 / |q|² (the rotation of q / |q|).
    """
    q = np.asarray(q_wxyz, dtype=float)
    if q.ndim == 1:
        w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
        s = 2.0 / (w * w + x * x + y * y + z * z)
        return np.array([
            [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
            [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
            [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)],
        ])
    return _quats_to_matrices(q)


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """R = exp([v]x) of a rotation vector v (3,) [rad]: q = (cos(|v|/2), sin(|v|/2) v / |v|),
    then R(q); scipy's ``Rotation.from_rotvec(v).as_matrix()`` with its operations in its
    order (Taylor series of sin(t/2)/t below 1e-3 rad), so the same float64 values."""
    v0, v1, v2 = float(rotvec[0]), float(rotvec[1]), float(rotvec[2])
    angle = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if angle <= 1e-3:
        angle2 = angle * angle
        scale = 0.5 - angle2 / 48 + angle2 * angle2 / 3840
    else:
        scale = math.sin(angle / 2) / angle
    x, y, z, w = scale * v0, scale * v1, scale * v2, math.cos(angle / 2)
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return np.array([
        [x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)],
        [2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)],
        [2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2],
    ])


def _quats_to_matrices(q: np.ndarray) -> np.ndarray:
    """quat_to_matrix of a batch (..., 4) -> (..., 3, 3)."""
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    s_n = 2.0 / np.einsum("...i,...i->...", q, q)
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1.0 - s_n * (qy * qy + qz * qz)
    out[..., 0, 1] = s_n * (qx * qy - qw * qz)
    out[..., 0, 2] = s_n * (qx * qz + qw * qy)
    out[..., 1, 0] = s_n * (qx * qy + qw * qz)
    out[..., 1, 1] = 1.0 - s_n * (qx * qx + qz * qz)
    out[..., 1, 2] = s_n * (qy * qz - qw * qx)
    out[..., 2, 0] = s_n * (qx * qz - qw * qy)
    out[..., 2, 1] = s_n * (qy * qz + qw * qx)
    out[..., 2, 2] = 1.0 - s_n * (qx * qx + qy * qy)
    return out


def vec3(values: Iterable[float]) -> V:
    """A 3-vector as the messages carry it (a tuple of 3 floats) from any 3 numbers."""
    x, y, z = (float(v) for v in values)
    return (x, y, z)


def euler_of_quats(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions -> (N, 3) (roll, pitch, yaw) [rad], ZYX, the vectorised ``to_euler``."""
    q = np.asarray(q_wxyz, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack((roll, pitch, yaw), axis=-1)
