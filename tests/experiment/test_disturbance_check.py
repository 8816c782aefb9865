"""disturbance_check.py: a 2-D zonotope's membership by its facets (against points on, inside
and outside a known parallelogram), residuals that are exactly zero on the MPC's own model
and an added disturbance found on exactly the step and axis it was put in; and a lockstep
flight reports both shares."""
from __future__ import annotations

import numpy as np
import pytest

from schemas.profile import load_profile
from services.experiment.config import FlightConfig, Setting
from services.experiment.disturbance_check import fractions, residuals, zonotope_excess
from services.experiment.flight import fly
from services.mpc.config import load_mpc_config
from services.mpc.controller import load_design
from services.mpc.polytope import Generator, GeneratorSet


def test_zonotope_excess_of_a_parallelogram():
    # {a (1, 0) + b (1, 1): |a| <= 1, |b| <= 0.5}: vertices (+-1.5, +-0.5), (+-0.5, +-0.5)
    g = GeneratorSet((Generator(np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([1.0, 0.5]), np.zeros(2)),))
    assert zonotope_excess(g, np.array([1.5, 0.5])) == pytest.approx(1.0)
    assert zonotope_excess(g, np.array([0.0, 0.0])) == 0.0
    assert zonotope_excess(g, np.array([0.4, 0.25])) < 1.0
    assert zonotope_excess(g, np.array([-0.6, 0.5])) > 1.0      # beyond the edge x - y = -1
    assert zonotope_excess(g, np.array([0.0, 0.6])) == pytest.approx(1.2)


@pytest.fixture(scope="module")
def model():
    """deploy/mpc.toml's design, from its own set cache (as the lockstep flights use it)."""
    cfg = load_mpc_config("deploy/mpc.toml")
    profile = load_profile(cfg.profile_path)
    return cfg, profile, load_design(profile, cfg, "robust")


def simulate(design, modes, u, x0, kick: tuple[int, int, float] | None = None) -> np.ndarray:
    """x_{k+1} = A x_k + B1(tau_k) u_{k-1} + B2(tau_k) u_k (+ kick = (step, coordinate, size))."""
    by_id = {d.mode_id: d.model for d in design.modes}
    x = np.zeros((len(u), 6))
    x[0] = x0
    for k in range(len(u) - 1):
        m = by_id[int(modes[k])]
        x[k + 1] = m.a @ x[k] + m.b1 @ (u[k - 1] if k else u[0]) + m.b2 @ u[k]
        if kick is not None and kick[0] == k:
            x[k + 1, kick[1]] += kick[2]
    return x


def test_residuals_are_zero_on_the_model_and_find_an_added_disturbance(model):
    cfg, profile, design = model
    rng = np.random.default_rng(1)
    k_steps = 60
    modes = rng.choice([m.mode_id for m in design.modes], size=k_steps)
    u = rng.uniform(-0.2, 0.2, size=(k_steps, 3))
    x0 = np.array([0.3, -0.2, -1.0, 0.1, 0.0, 0.0])
    x = simulate(design, modes, u, x0)
    assert np.abs(residuals(x, u, modes, design)).max() < 1e-12
    f = fractions(x, x, u, modes, design, cfg, profile.usable_modes())
    assert (f.residual_outside, f.w_hat_outside) == (0.0, 0.0) and f.steps == k_steps - 1
    kick = 2.5 * cfg.errors.process_accel_mps2 * design.period_s   # on v_e: 2.5 x W's a T
    x2 = simulate(design, modes, u, x0, kick=(19, 4, kick))
    r = residuals(x2, u, modes, design)
    assert np.argwhere(np.abs(r) > 1e-9).tolist() == [[19, 4]]
    f2 = fractions(x2, x, u, modes, design, cfg, profile.usable_modes())
    assert f2.residual_outside == pytest.approx(1 / (k_steps - 1)) and f2.w_hat_outside == 0.0
    assert f2.residual_worst == pytest.approx(2.5)


@pytest.mark.slow
def test_a_lockstep_flight_reports_both_shares():
    score, _log = fly(Setting(controller="rampc", alpha=0.01), FlightConfig(time_scale=2.0))
    assert 0.0 <= score.w_hat_outside <= 1.0 and 0.0 < score.residual_outside <= 1.0
    assert score.residual_worst > 1.0     # the hover model has no attitude lag (docs/EXPERIMENT.md)
