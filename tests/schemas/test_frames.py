"""schemas/frames.py implements the convention of schemas/messages.py: unit (w, x, y, z),
body FRD -> world NED, ZYX Euler angles; checked against scipy's Rotation (an independent
implementation of the same Hamilton convention) and against hand-worked rotations."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from schemas.frames import (
    euler_of_quats,
    from_euler,
    level_with_yaw,
    qconj,
    qmul,
    qnormalize,
    quat_to_matrix,
    rotate,
    rotate_inverse,
    rotvec_to_matrix,
    to_euler,
    yaw_of,
)

angle = st.floats(-math.pi, math.pi)
tilt = st.floats(-1.5, 1.5)  # away from the pitch = +-90 deg gimbal lock
quat = st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda q: sum(c * c for c in q) > 1e-3)


def _scipy(q) -> Rotation:
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


def test_a_90_degree_yaw_turns_body_forward_into_world_east():
    q = from_euler(0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(rotate(q, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0), atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(q) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


def test_a_positive_roll_turns_body_right_toward_world_down():
    q = from_euler(math.pi / 2, 0.0, 0.0)
    np.testing.assert_allclose(rotate(q, (0.0, 1.0, 0.0)), (0.0, 0.0, 1.0), atol=1e-15)


def test_a_positive_pitch_lifts_the_nose():
    q = from_euler(0.0, 0.3, 0.0)
    assert rotate(q, (1.0, 0.0, 0.0))[2] == pytest.approx(-math.sin(0.3))


@settings(max_examples=200, deadline=None)
@given(quat)
def test_matrix_equals_scipy_and_needs_no_unit_quaternion(q):
    np.testing.assert_allclose(quat_to_matrix(q), _scipy(q).as_matrix(), atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.lists(quat, min_size=1, max_size=20))
def test_batched_matrices_equal_one_at_a_time(qs):
    batch = quat_to_matrix(np.array(qs))
    assert batch.shape == (len(qs), 3, 3)
    for q, m in zip(qs, batch, strict=True):
        np.testing.assert_allclose(m, quat_to_matrix(q), atol=1e-14)


@settings(max_examples=200, deadline=None)
@given(tilt, tilt, angle)
def test_euler_equals_scipy_zyx_and_round_trips(roll, pitch, yaw):
    q = from_euler(roll, pitch, yaw)
    assert q[0] >= 0.0 and math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(q),
                               Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix(), atol=1e-12)
    r, p, y = to_euler(q)
    np.testing.assert_allclose([r, p], [roll, pitch], atol=1e-9)
    assert math.isclose(math.remainder(y - yaw, 2 * math.pi), 0.0, abs_tol=1e-9)
    assert yaw_of(q) == pytest.approx(y, abs=1e-12)
    np.testing.assert_allclose(euler_of_quats(np.array([q]))[0], (r, p, y), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(quat, quat, st.tuples(*[st.floats(-10.0, 10.0)] * 3))
def test_product_composes_rotations_and_the_conjugate_inverts(a, b, v):
    a, b = qnormalize(a), qnormalize(b)
    np.testing.assert_allclose(quat_to_matrix(qmul(a, b)), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-12)
    np.testing.assert_allclose(rotate(a, v), quat_to_matrix(a) @ v, atol=1e-12)
    np.testing.assert_allclose(rotate_inverse(a, rotate(a, v)), v, atol=1e-12)
    np.testing.assert_allclose(qmul(a, qconj(a)), (1.0, 0.0, 0.0, 0.0), atol=1e-12)


def test_normalise_picks_w_nonnegative_and_maps_degenerate_input_to_identity():
    assert qnormalize((-2.0, 0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0)
    assert qnormalize((0.0, 0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0)
    assert qnormalize((math.nan, 0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(qnormalize((-1.0, 1.0, 0.0, 0.0)), (0.5 ** 0.5, -(0.5 ** 0.5), 0.0, 0.0))


def test_level_with_yaw_is_the_pure_heading():
    assert level_with_yaw(0.7) == pytest.approx(from_euler(0.0, 0.0, 0.7))


@pytest.mark.parametrize("scale", [0.0, 1e-9, 1e-5, 9.99e-4, 1e-3, 1.001e-3, 0.05, 1.0, 3.0])
def test_rotvec_to_matrix_is_scipys_from_rotvec_bit_for_bit(scale: float):
    rng = np.random.default_rng(11)
    for v in rng.normal(size=(500, 3)) * scale:
        np.testing.assert_array_equal(rotvec_to_matrix(v), Rotation.from_rotvec(v).as_matrix())
