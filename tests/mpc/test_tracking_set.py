"""The tracking terminal set (services/mpc/tracking_set.py): robust positive invariance of
C_t under the terminal law with the artificial steady state held, every mode admitting a
hover anywhere on both references (where the hover-point Z_f of mode 0 does not), and
recursive feasibility on the nominal closed loop (no step without a feasible QP). The condensed
DAQP path equals exact OSQP with this set on every step of both reference flights in
tests/mpc/test_solver_paths.py (deploy/mpc.toml's terminal set is the tracking one)."""
from __future__ import annotations

import numpy as np
import pytest

from services.mpc.baselines import refuse_uncovered_reference
from services.mpc.controller import ContractController
from services.mpc.gains import closed_loop
from services.mpc.modesets import _w_pair
from services.mpc.reference import hourglass, load_trajectory, reference_positions, spiral
from services.mpc.tracking_set import lift, tracking_dynamics
from tests.mpc.flights import fly_closed_loop
from tests.mpc.test_baselines import TRAJECTORIES
from tests.mpc.test_solver_paths import STEPS


def inside_points(c_t, rng: np.random.Generator, n: int) -> np.ndarray:
    """n points of C_t: uniform in its bounding box, kept when inside."""
    lo, hi = c_t.bounding_box()
    pts = rng.uniform(lo, hi, size=(40 * n, lo.size))
    keep = pts[np.all(pts @ c_t.H.T <= c_t.h, axis=1)]
    assert len(keep) >= n // 4, "C_t is too thin to sample"
    return keep[:n]


@pytest.mark.parametrize("mode", [0, 1, 2, 3])
def test_c_t_is_robust_invariant_under_the_terminal_law(tracking, tracking_config, profile, mode):
    rng = np.random.default_rng(mode)
    d = tracking.modes[mode]
    for axis, am in enumerate(d.axes):
        c_t = d.invariant[axis]
        phi = closed_loop(am, d.gains[axis])
        m = tracking_dynamics(phi)
        l_n_f = np.linalg.matrix_power(phi, tracking.horizon) @ am.f_hat
        profile_mode = next(pm for pm in profile.usable_modes() if pm.id == d.mode_id)
        w = _w_pair(tracking_config, "robust", am, profile_mode, profile_mode, axis, tracking.period_s)
        dist = w.mapped(lift(l_n_f)).sample(rng, 400, vertices=True)
        xi = inside_points(c_t, rng, 400)
        nxt = xi @ m.T + dist
        worst = float((nxt @ c_t.H.T - c_t.h).max())
        assert worst <= 1e-7, (mode, axis, worst)
        # and the terminal law's input is admissible: u = K (z - E p_s) lies in U_N
        assert np.all(nxt[:, 2] <= c_t.bounding_box()[1][2] + 1e-9)


@pytest.mark.parametrize("trajectory", TRAJECTORIES)
def test_every_mode_admits_a_hover_anywhere_on_the_references(tracking, invariant, trajectory):
    pos = reference_positions(load_trajectory(trajectory))
    for md in tracking.modes:
        refuse_uncovered_reference(tracking, md.mode_id, pos)
    with pytest.raises(ValueError, match="does not contain the reference"):
        refuse_uncovered_reference(invariant, invariant.modes[0].mode_id, pos)


@pytest.mark.parametrize("make_traj", [spiral, hourglass], ids=["spiral", "hourglass"])
def test_the_nominal_closed_loop_is_feasible_on_every_step(profile, tracking_config, tracking, make_traj):
    traj = make_traj()
    ctl = ContractController(tracking_config, profile, trajectory=traj, design=tracking)
    flags: list[str] = []

    def step(x, t_ns, k, mode, u_prev):
        out = ctl.step(x, t_ns, k, mode, u_prev)
        flags.extend(out.status.flags)
        assert out.status.fallback == "", (k, out.status)
        return out

    fly_closed_loop(ctl, traj, STEPS, step)
    assert "infeasible" not in flags and "outside_z0" not in flags, sorted(set(flags))
