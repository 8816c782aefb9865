"""Robust constraint satisfaction and recursive feasibility of RAMPC in closed loop on the
linear model (Theorem V.1), SAMPC's violation rate, and the alpha = 1 mode choice."""
from __future__ import annotations

import msgspec
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.mpc.controller import ContractController
from services.mpc.reference import MinJerkTrajectory, hourglass, spiral
from tests.mpc.plant import simulate


@pytest.fixture(scope="module")
def rampc(robust, profile, config):
    return ContractController(config, profile, hourglass(), design=robust)


def aggressive_targets(rng: np.random.Generator, n_targets: int, dwell_s: float,
                       far: float) -> MinJerkTrajectory:
    """Hover targets beyond the tightened volume, reached in short min-jerk hops."""
    pts = np.c_[rng.uniform(-far, far, (n_targets, 2)), -rng.uniform(0.1, 2.6, n_targets)]
    pts[0] = (0, 0, -1.0)
    times = np.arange(n_targets) * dwell_s
    return MinJerkTrajectory(times, pts, np.zeros_like(pts))


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31), vertices=st.booleans(),
       reference=st.sampled_from(["hourglass", "spiral", "aggressive"]))
def test_rampc_never_violates_x_or_u_and_stays_feasible(rampc, seed, vertices, reference):
    rng = np.random.default_rng(seed)
    traj = {"hourglass": hourglass(), "spiral": spiral(),
            "aggressive": aggressive_targets(rng, 12, 1.0, 2.8)}[reference]
    n = rampc.design.horizon
    refs = lambda k: traj.horizon(k * 0.05, n, 0.05)  # noqa: E731
    x0 = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])
    run = simulate(rampc, 300, rng, x0, vertices, refs)
    assert run.violations == 0
    assert not any("infeasible" in f for f in run.flags)


def test_rampc_long_adversarial_run_is_robust(rampc):
    rng = np.random.default_rng(7)
    traj = aggressive_targets(rng, 40, 0.8, 3.0)
    refs = lambda k: traj.horizon(k * 0.05, rampc.design.horizon, 0.05)  # noqa: E731
    run = simulate(rampc, 1500, rng, np.array([0, 0, -1.0, 0, 0, 0]), True, refs)
    assert run.violations == 0
    assert not any(f for f in run.flags)
    u = np.array(run.u)
    assert np.max(np.abs(u[:, :2])) > 0.2  # the constraints were exercised, not idle


def test_sampc_empirical_violation_rate_below_zeta(stochastic, profile, config):
    cfg = msgspec.structs.replace(config, controller="sampc")
    ctl = ContractController(cfg, profile, spiral(), design=stochastic)
    rng = np.random.default_rng(3)
    traj = aggressive_targets(rng, 20, 1.0, 3.0)
    refs = lambda k: traj.horizon(k * 0.05, ctl.design.horizon, 0.05)  # noqa: E731
    run = simulate(ctl, 800, rng, np.array([0, 0, -1.0, 0, 0, 0]), False, refs, stochastic=True)
    assert run.violations / 800 < cfg.sampc.zeta


def test_alpha_one_chooses_cheapest_mode_essentially_always_when_holding(robust, profile, config):
    """alpha = 1 (power in W): holding a hover point under disturbances, the cheapest mode
    wins essentially always. (On the hourglass with Q = 10 I on position it does not: the
    tracking-cost gap of the tighter mode-0 tilt range exceeds (N+1) * 0.09 W; docs/mpc.md.)"""
    cfg = msgspec.structs.replace(config, cost=msgspec.structs.replace(config.cost, alpha=1.0))
    hold = MinJerkTrajectory(np.array([0.0, 20.0]), np.array([[0, 0, -1.0]] * 2), np.zeros((2, 3)))
    ctl = ContractController(cfg, profile, hold, design=robust)
    run = simulate(ctl, 280, np.random.default_rng(4), np.array([0, 0, -1.0, 0, 0, 0]), False)
    cheapest = min(profile.usable_modes(), key=lambda m: m.power_w).id
    assert np.mean(np.array(run.modes[1:]) == cheapest) >= 0.97
