"""Hover-linearised position dynamics of a multirotor (eq. (1) of the report, w_c = 0).

State x = [p_n, p_e, p_d, v_n, v_e, v_d] (NED, m and m/s); input u = [roll, pitch,
thrust_accel] (rad, rad, m/s^2, DESIGN.md §2). With an FRD body and a NED world, the
thrust acts along -z_body; to first order around hover (yaw 0):

- positive pitch (nose up) tilts the thrust backwards: a_n = -g * pitch;
- positive roll (right side down) tilts it to the right: a_e = +g * roll;
- positive thrust_accel is more upward specific thrust: a_d = -thrust_accel.

The dynamics decouple per axis: axis n is driven by pitch, e by roll, d by thrust.
"""
from __future__ import annotations

import numpy as np

N_STATE = 6
N_INPUT = 3
#: per world axis (n, e, d): index of the input that drives it, and its gain
AXIS_INPUT = (1, 0, 2)


def axis_gains(gravity_mps2: float) -> np.ndarray:
    """Acceleration per unit input for axes (n, e, d): (-g, +g, -1)."""
    return np.array([-gravity_mps2, gravity_mps2, -1.0])


def continuous_model(gravity_mps2: float = 9.81) -> tuple[np.ndarray, np.ndarray]:
    """A_c (6x6) and B_c (6x3) of eq. (1): p' = v, v' = B_acc u."""
    a_c = np.zeros((N_STATE, N_STATE))
    a_c[0:3, 3:6] = np.eye(3)
    b_c = np.zeros((N_STATE, N_INPUT))
    for axis, (inp, gain) in enumerate(zip(AXIS_INPUT, axis_gains(gravity_mps2), strict=True)):
        b_c[3 + axis, inp] = gain
    return a_c, b_c
