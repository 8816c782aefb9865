"""MAVLink covariances <-> the stack's (core, numpy only).

MAVLink's ODOMETRY / VISION_POSITION_ESTIMATE carry a 6x6 covariance as its upper right
triangle, row-major, 21 floats (common.xml: pose over [x, y, z, roll, pitch, yaw],
velocity over [vx, vy, vz, rollspeed, pitchspeed, yawspeed]); NaN in the first element
means "unknown". The stack's are 6x6 row-major over [p_n, p_e, p_d, v_n, v_e, v_d]
(schemas/messages.py). A covariance moves between frames as C' = R C R^T.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: (row, col) of each of the 21 elements of an upper-right triangle, row-major
URT = [(i, j) for i in range(6) for j in range(i, 6)]


def to_urt(c6: np.ndarray) -> list[float]:
    """The 21-float upper-right triangle of a 6x6 matrix."""
    return [float(c6[i, j]) for i, j in URT]


def from_urt(u: Sequence[float]) -> np.ndarray:
    """The symmetric 6x6 matrix of a 21-float upper-right triangle."""
    c = np.zeros((6, 6))
    for (i, j), x in zip(URT, u, strict=True):
        c[i, j] = c[j, i] = x
    return c


def known(u: Sequence[float]) -> bool:
    """False when MAVLink says "unknown" (NaN first element) or anything is not finite in
    the translational 3x3 block."""
    return len(u) == 21 and all(math.isfinite(u[k]) for k in (0, 1, 2, 6, 7, 11))


def rotated(r: np.ndarray, c3: np.ndarray) -> np.ndarray:
    """C' = R C R^T: a 3x3 covariance expressed in the frame R maps into."""
    return r @ c3 @ r.T


def block6(c_pos: np.ndarray, c_vel: np.ndarray) -> list[float]:
    """The stack's 36-float [p, v] covariance from its two 3x3 blocks (no cross terms)."""
    c = np.zeros((6, 6))
    c[:3, :3], c[3:, 3:] = c_pos, c_vel
    return [float(x) for x in c.ravel()]


def mavlink_6x6(c3: np.ndarray, rotational_var: float) -> list[float]:
    """A MAVLink 21-float covariance: a translational 3x3 block and the rotational
    variance on the diagonal (NaN: unknown), no cross terms."""
    c = np.zeros((6, 6))
    c[:3, :3] = c3
    for k in range(3, 6):
        c[k, k] = rotational_var
    return to_urt(c)
