"""Model signs (NED / FRD) and the exact discretisation of eq. (2)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from services.mpc.discretisation import discretise
from services.mpc.model import continuous_model

G = 9.81


def thrust_accel_world(roll: float, pitch: float, thrust: float) -> np.ndarray:
    """Exact specific force + gravity in NED for body FRD, thrust (g + thrust) along -z_b."""
    r = Rotation.from_euler("ZYX", [0.0, pitch, roll])
    return r.apply([0.0, 0.0, -(G + thrust)]) + np.array([0.0, 0.0, G])


@pytest.mark.parametrize("u", [(0.02, 0, 0), (0, 0.02, 0), (0, 0, 0.5), (-0.01, 0.015, -0.3)])
def test_linear_model_matches_rotated_thrust_to_first_order(u):
    _, b_c = continuous_model(G)
    exact = thrust_accel_world(*u)
    np.testing.assert_allclose(b_c[3:] @ np.array(u), exact, atol=2e-3 * G)


def test_pitch_up_accelerates_south_and_roll_right_accelerates_east():
    _, b_c = continuous_model(G)
    assert (b_c[3:] @ [0, 0.1, 0])[0] < 0
    assert (b_c[3:] @ [0.1, 0, 0])[1] > 0
    assert (b_c[3:] @ [0, 0, 1.0])[2] < 0


def fine_integral(a_c, b_c, t0, t1, period, n=4001):
    """Trapezoid rule on n points of e^{A_c (T - t)} B_c (stepped by e^{-A_c h})."""
    ts = np.linspace(t0, t1, n)
    step = expm(-a_c * (ts[1] - ts[0])) if n > 1 else np.eye(a_c.shape[0])
    cur = expm(a_c * (period - t0))
    vals = []
    for _ in ts:
        vals.append(cur @ b_c)
        cur = cur @ step
    return np.trapezoid(np.array(vals), ts, axis=0)


@pytest.mark.parametrize("delta", [0.0, 0.01, 0.024, 0.03, 0.038, 0.05])
def test_b1_plus_b2_is_zoh_and_both_match_numerical_integration(delta):
    a_c, b_c = continuous_model(G)
    m = discretise(a_c, b_c, 0.05, delta)
    zoh = fine_integral(a_c, b_c, 0.0, 0.05, 0.05)
    np.testing.assert_allclose(m.b1 + m.b2, zoh, atol=1e-9)
    np.testing.assert_allclose(m.b1, fine_integral(a_c, b_c, 0.0, delta, 0.05), atol=1e-9)
    np.testing.assert_allclose(m.b2, fine_integral(a_c, b_c, delta, 0.05, 0.05), atol=1e-9)
    np.testing.assert_allclose(m.a, expm(a_c * 0.05))


def test_augmented_model_stacks_previous_input():
    a_c, b_c = continuous_model(G)
    m = discretise(a_c, b_c, 0.05, 0.03)
    a_hat, b_hat, f_hat = m.augmented()
    x, u_prev, u = np.arange(6.0), np.array([0.1, -0.2, 0.3]), np.array([0.05, 0.0, -1.0])
    z_next = a_hat @ np.r_[x, u_prev] + b_hat @ u
    np.testing.assert_allclose(z_next[:6], m.a @ x + m.b1 @ u_prev + m.b2 @ u)
    np.testing.assert_allclose(z_next[6:], u)
    assert f_hat.shape == (9, 6)


def test_delay_outside_period_is_refused():
    a_c, b_c = continuous_model(G)
    with pytest.raises(ValueError, match="delta_s"):
        discretise(a_c, b_c, 0.05, 0.06)
