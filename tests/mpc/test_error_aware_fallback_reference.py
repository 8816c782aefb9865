"""Error-aware selection, safety fallbacks, reference trajectories."""
from __future__ import annotations

import msgspec
import numpy as np
import pytest

from services.mpc.controller import ContractController
from services.mpc.error_aware import error_costs
from services.mpc.rampc import ModeSelector
from services.mpc.reference import MinJerkTrajectory, hourglass, load_trajectory, spiral


def zero_error_profile(profile):
    """Every error std zero: the estimator's and (errors.source = "fused") the fused state's."""
    zero = {"sigma_m": (0.0, 0.0, 0.0), "sigma_vel_mps": (0.0, 0.0, 0.0)}
    modes = [msgspec.structs.replace(m, **zero, fused=m.fused and msgspec.structs.replace(m.fused, **zero))
             for m in profile.modes]
    return msgspec.structs.replace(profile, modes=modes)


def test_error_aware_equals_rampc_when_error_terms_are_zero(robust, profile, config):
    p0 = zero_error_profile(profile)
    extra = error_costs(robust, p0.usable_modes(), config)
    assert np.all(extra == 0.0)
    ea = ModeSelector(robust, config, extra_cost=extra)
    ra = ModeSelector(robust, config)
    traj = spiral()
    x = np.array([1.4, 0.1, -1.0, 0.0, 0.5, 0.0])
    for k in range(0, 300, 15):
        ref = traj.horizon(k * 0.05, robust.horizon, 0.05)
        a, b = ea.step(x, np.zeros(3), 3, ref), ra.step(x, np.zeros(3), 3, ref)
        assert a.best == b.best
        np.testing.assert_allclose(a.totals, b.totals, rtol=1e-6)


def mode_choice(selector, x, ref, i=3):
    return selector.step(x, np.zeros(3), i, ref).best


def test_error_aware_choice_moves_with_reference_aggressiveness_and_constraint_closeness(
        estimator_robust, profile, estimator_config):
    """On the estimator's own contracts (where mode 3 is the most accurate mode and has the
    largest sets; with the fused ones the modes barely differ). What we found (docs/mpc.md):
    the error-aware extra cost is a per-mode constant that
    favours the most accurate mode (3) by a margin; RAMPC's nominal cost differences
    come only from B1/B2 (delay) and the tightening. So

    - at rest or on a gentle reference both pick mode 3 (nominal costs nearly tie, the
      error term breaks the tie towards accuracy);
    - on an aggressive step reference the nominal cost grows with delay, and RAMPC
      moves to faster modes more often than the error-aware variant;
    - close to a binding constraint (the tighter sets of the less accurate modes cost
      nominal performance) both move towards the accurate mode with its larger sets.
    The test asserts the direction observed: the error-aware variant never picks a
    faster (less accurate) mode more often than RAMPC, and near the constraint both
    pick the mode with the largest tightened tilt range (mode 3)."""
    robust, config = estimator_robust, estimator_config
    ea = ModeSelector(robust, config, extra_cost=error_costs(robust, profile.usable_modes(), config))
    ra = ModeSelector(robust, config)
    n = robust.horizon
    hover = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])
    gentle = np.tile([0.0, 0.0, -1.0, 0, 0, 0], (n + 1, 1))
    assert mode_choice(ea, hover, gentle) == 3
    fast_counts = {"ea": 0, "ra": 0}
    for scale in (0.5, 1.0, 1.5, 2.0):
        step = MinJerkTrajectory(np.array([0.0, 1.0]), np.array([[0, 0, -1.0], [scale, 0, -1.0]]),
                                 np.zeros((2, 3)))
        for t in np.arange(0.0, 1.0, 0.1):
            ref = step.horizon(t, n, 0.05)
            x = np.r_[step.sample(t)[:3] * 0.8, step.sample(t)[3:]]
            fast_counts["ea"] += mode_choice(ea, x, ref) < 3
            fast_counts["ra"] += mode_choice(ra, x, ref) < 3
    assert fast_counts["ea"] <= fast_counts["ra"]
    near = np.array([2.1, 0.0, -1.0, 1.2, 0.0, 0.0])  # racing towards the north wall
    ref = np.tile([2.5, 0.0, -1.0, 0, 0, 0], (n + 1, 1))
    assert mode_choice(ra, near, ref) == 3 and mode_choice(ea, near, ref) == 3


def test_nan_estimate_gives_no_setpoint_and_is_flagged(robust, profile, config):
    ctl = ContractController(config, profile, hourglass(), design=robust)
    out = ctl.step(np.array([0, np.nan, -1, 0, 0, 0]), 0, 0, 3, np.zeros(3))
    assert out.setpoint is None and "nan_estimate" in out.status.flags
    assert out.contract.mode_id == 3 and out.contract.from_frame_seq == 1


def test_infeasible_qp_falls_back_to_shifted_plan_then_feedback_clamped(robust, profile, config):
    ctl = ContractController(config, profile, hourglass(), design=robust)
    ok = ctl.step(np.array([0, 0, -1.0, 0, 0, 0]), 0, 0, 3, np.zeros(3))
    assert ok.setpoint is not None and ok.u is not None and ctl.plan is not None
    assert ok.status.fallback == "" and ok.setpoint.apply_at_ns == round((0.038 + config.downstream_latency_s) * 1e9)
    far = np.array([2.45, 0, -1.0, 1.9, 0, 0])  # cannot stop before the wall: infeasible
    out = ctl.step(far, 50_000_000, 1, 3, ok.u)
    assert "infeasible" in out.status.flags and out.status.fallback == "shifted" and out.u is not None
    np.testing.assert_allclose(out.u, np.clip(ctl.plan.u[1], -4, 4))
    out = ctl.step(far, 20 * 50_000_000, 20, 3, ok.u)
    assert out.status.fallback == "feedback" and out.u is not None
    assert abs(out.u[0]) <= 0.5236 and abs(out.u[1]) <= 0.5236 and abs(out.u[2]) <= 4.0


def test_min_jerk_hits_waypoints_with_their_velocities_and_zero_acceleration():
    traj = MinJerkTrajectory(np.array([0.0, 2.0]), np.array([[0, 0, -1.0], [1, 2, -1.5]]),
                             np.array([[0, 0, 0], [0.5, 0, 0.0]]))
    np.testing.assert_allclose(traj.sample(2.0), [1, 2, -1.5, 0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(traj.sample(0.0), [0, 0, -1, 0, 0, 0], atol=1e-12)
    h = 1e-5
    acc = (traj.sample(2.0 - h)[3:] - traj.sample(2.0 - 2 * h)[3:]) / h
    assert np.all(np.abs(acc) < 1e-3)


def test_hourglass_and_spiral_match_design_and_their_files():
    hg, sp = hourglass(), spiral()
    assert hg.duration_s == pytest.approx(14.0) and sp.duration_s == pytest.approx(17.0)
    assert np.all(hg.positions[:, 2] == -1.0) and np.all(hg.velocities == 0.0)
    assert abs(np.mean(sp.positions[:, 2]) + 1.0) < 0.1
    assert np.linalg.norm(sp.positions[-1, :2]) < 1e-9 < np.linalg.norm(sp.positions[0, :2])
    for gen, path in ((hg, "deploy/trajectories/hourglass.toml"),
                      (sp, "deploy/trajectories/spiral.toml")):
        loaded = load_trajectory(path)
        for t in np.linspace(0, gen.duration_s, 37):
            np.testing.assert_allclose(loaded.sample(t), gen.sample(t), atol=1e-3)


def test_horizon_equals_sampling_each_time_before_during_and_after_the_trajectory():
    for traj in (spiral(), hourglass()):
        for t0 in np.linspace(-1.0, traj.times[-1] + 1.0, 120):
            expected = np.array([traj.sample(t0 + j * 0.05) for j in range(16)])
            np.testing.assert_allclose(traj.horizon(t0, 15, 0.05), expected, atol=1e-12)
