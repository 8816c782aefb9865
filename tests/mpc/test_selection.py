"""The latency-aware rule (services/mpc/selection.py) on cases where latency matters.

Two modes with the same error but different delays: the shorter delay has the smaller
expected closed-loop cost, by more the larger the process noise (Algorithm 1 adds
nothing per mode and cannot tell them apart); two modes with the same delay: the more
accurate one wins; and the rule's per-mode constant is the closed form it claims
(tr(P Sigma_w) from the DARE, checked against a long simulation of the LQR loop)."""
from __future__ import annotations

import msgspec
import numpy as np
import pytest

from services.mpc.discretisation import discretise
from services.mpc.gains import lqr_gain, stage_weights
from services.mpc.model import AXIS_INPUT, continuous_model
from services.mpc.modesets import Design, ModeDesign
from services.mpc.selection import latency_costs, noise_covariance, stage_noise_cost
from services.mpc.sets import axis_model


def design(config, period_s, deltas):
    a_c, b_c = continuous_model(config.gravity_mps2)
    modes = []
    for i, d in enumerate(deltas):
        model = discretise(a_c, b_c, period_s, d)
        modes.append(ModeDesign(i, d, 1.0, model, [axis_model(model, a) for a in range(3)], np.zeros((3, 3)), []))
    return Design("robust", config.horizon_steps, period_s, modes, {})


def with_noise(config, accel):
    """W at accel [m/s^2], and the rule pricing W's noise (no measured residual rms)."""
    return msgspec.structs.replace(config, errors=msgspec.structs.replace(config.errors, process_accel_mps2=accel),
                                   latency_noise_rms_mps2=(0.0, 0.0, 0.0))


def test_a_measured_residual_rms_replaces_ws_noise_per_axis(config, profile):
    period = profile.frame_period_s
    cfg = msgspec.structs.replace(with_noise(config, 0.2), latency_noise_rms_mps2=(0.3, 0.0, 0.05))
    assert np.allclose(noise_covariance(cfg, period, 0), np.diag([(0.3 * period**2 / 2) ** 2, (0.3 * period) ** 2]))
    assert np.allclose(noise_covariance(cfg, period, 1), noise_covariance(with_noise(config, 0.2), period, 1))
    assert np.allclose(noise_covariance(cfg, period, 2), np.diag([(0.05 * period**2 / 2) ** 2, (0.05 * period) ** 2]))


def test_a_shorter_delay_costs_less_when_the_errors_are_equal(config, profile):
    m = profile.usable_modes()[3]
    period = profile.frame_period_s
    d = design(config, period, [0.010, 0.045])
    gaps = []
    for accel in (0.2, 2.0):
        c = latency_costs(d, [m, m], with_noise(config, accel))
        assert c[0] < c[1]
        gaps.append(c[1] - c[0])
    assert gaps[1] > 2 * gaps[0]           # the value of latency grows with the disturbance


def test_with_equal_delays_the_more_accurate_mode_wins(config, profile):
    modes = profile.usable_modes()
    d = design(config, profile.frame_period_s, [0.030, 0.030])
    worse, better = modes[0], modes[3]     # mode 0 has the larger sigma on every axis
    c = latency_costs(d, [worse, better], config)
    assert c[1] < c[0]


@pytest.mark.slow  # a long LQR closed loop, averaged
def test_the_noise_cost_is_the_lqr_loops_mean_stage_cost(config, profile):
    period = profile.frame_period_s
    cfg = with_noise(config, 2.0)
    am = design(cfg, period, [0.03]).modes[0].axes[0]
    w = stage_weights((cfg.cost.q_pos[0], cfg.cost.q_vel[0]), cfg.cost.r_input[AXIS_INPUT[0]])
    sigma_w = noise_covariance(cfg, period, 0)
    cost_w, cost_e = stage_noise_cost(am, w, sigma_w, np.zeros((2, 2)))
    assert cost_e == 0.0
    k, _ = lqr_gain(am, *w)
    rng = np.random.default_rng(0)
    half = np.sqrt(3.0 * np.diag(sigma_w))
    z, total, steps = np.zeros(3), 0.0, 200000
    for _ in range(steps):
        u = k @ z
        total += z @ w[0] @ z + w[1] * u * u
        z = am.a_hat @ z + am.b_hat * u + am.f_hat @ rng.uniform(-half, half)
    assert np.isclose(total / steps, cost_w, rtol=0.05)
