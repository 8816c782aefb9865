"""The vectorised UKF is filterpy's UKF, and the pre-integrated process model is exact."""
import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from filterpy.kalman import unscented_transform as filterpy_unscented_transform
from scipy.spatial.transform import Rotation

from schemas.frames import quat_to_matrix
from services.fusion.imu_history import ImuHistory
from services.fusion.model import DIM_X, VO_POSITION_VELOCITY, process_noise, propagate_one, propagate_sigmas
from services.fusion.ukf import BatchedUKF, merwe_weights, unscented_transform


def _imu_history(rng, n=40, period_ns=4_000_000):
    h = ImuHistory()
    for i in range(n):
        rot = Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix()
        f = rng.normal(0, 1.0, 3) + np.array([0, 0, -9.8])
        h.append(i * period_ns, rot @ f, rot)
    return h


def test_batched_predict_and_update_match_filterpy_per_sigma_point_loop():
    rng = np.random.default_rng(3)
    h = _imu_history(rng)
    pre = h.preintegrate(10_000_000, 90_000_000)
    q = process_noise(pre.dt_s, 0.3, 0.02)
    a = rng.normal(size=(DIM_X, DIM_X))
    x0, p0 = rng.normal(size=DIM_X), a @ a.T * 0.01 + np.eye(DIM_X) * 0.01
    fast = BatchedUKF(DIM_X, 0.5, 2.0, 0.0)
    fast.set_state(x0, p0)
    fast.predict_batch(lambda s: propagate_sigmas(s, pre), q)
    ref = UnscentedKalmanFilter(DIM_X, 6, pre.dt_s, hx=VO_POSITION_VELOCITY.one, fx=propagate_one,
                                points=MerweScaledSigmaPoints(DIM_X, 0.5, 2.0, 0.0))
    ref.x, ref.P, ref.Q = x0.copy(), p0.copy(), q
    ref.predict(pre=pre)
    np.testing.assert_allclose(fast.x, ref.x, atol=1e-10)
    np.testing.assert_allclose(fast.P, ref.P, atol=1e-10)
    z, r = rng.normal(size=6), np.diag(rng.uniform(0.01, 0.1, 6))
    assert fast.update_batch(z, r, VO_POSITION_VELOCITY.batch)
    ref.update(z, R=r)
    np.testing.assert_allclose(fast.x, ref.x, atol=1e-10)
    np.testing.assert_allclose(fast.P, ref.P, atol=1e-10)
    assert abs(fast.nis() - float(ref.y @ ref.SI @ ref.y)) < 1e-8


def test_one_preintegrated_step_equals_sample_by_sample_propagation():
    rng = np.random.default_rng(4)
    h = _imu_history(rng)
    x = rng.normal(size=DIM_X)[None, :]
    t_a, t_b = 6_000_000, 131_000_000  # both inside IMU intervals
    one = propagate_sigmas(x, h.preintegrate(t_a, t_b))
    cuts = [t_a, 8_000_000, 9_500_000, 40_000_000, 77_777_777, 120_000_000, t_b]
    step = x
    for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
        step = propagate_sigmas(step, h.preintegrate(lo, hi))
    np.testing.assert_allclose(one, step, atol=1e-12)


def test_gravity_cancels_at_rest():
    h = ImuHistory()
    for i in range(10):
        h.append(i * 4_000_000, np.array([0.0, 0.0, -9.80665]), np.eye(3))
    x = np.zeros((1, DIM_X))
    out = propagate_sigmas(x, h.preintegrate(0, 36_000_000))
    np.testing.assert_allclose(out, 0.0, atol=1e-12)


def test_quaternion_matrix_is_body_to_ned_like_scipy():
    rot = Rotation.from_euler("ZYX", [0.7, -0.2, 0.3])
    x, y, z, w = rot.as_quat()
    np.testing.assert_allclose(quat_to_matrix(np.array([w, x, y, z])), rot.as_matrix(), atol=1e-12)


def test_weights_transform_and_initial_state_are_filterpys_bit_for_bit():
    for n, alpha, beta, kappa in ((9, 0.5, 2.0, 0.0), (9, 1e-3, 2.0, 0.0), (4, 0.3, 1.0, 3.0 - 4)):
        points = MerweScaledSigmaPoints(n, alpha, beta, kappa)
        wm, wc = merwe_weights(n, alpha, beta, kappa)
        np.testing.assert_array_equal(wm, points.Wm)
        np.testing.assert_array_equal(wc, points.Wc)
        sigmas, noise = np.random.default_rng(n).normal(size=(2 * n + 1, n)), np.eye(n) * 0.1
        for ours, ref in zip(unscented_transform(sigmas, wm, wc, noise),
                             filterpy_unscented_transform(sigmas, wm, wc, noise), strict=True):
            np.testing.assert_array_equal(ours, ref)
        fast = BatchedUKF(n, alpha, beta, kappa)
        ref_ukf = UnscentedKalmanFilter(n, 3, 0.0, hx=None, fx=None, points=points)
        for name in ("x", "P", "Q", "R", "Wm", "Wc", "x_prior", "P_prior", "x_post", "P_post",
                     "sigmas_f", "K", "y", "S", "SI"):
            np.testing.assert_array_equal(getattr(fast, name), getattr(ref_ukf, name), err_msg=name)
