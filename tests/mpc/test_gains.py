"""Candidate gains and the classical baseline's terminal ingredients.

The bug these tests would have caught: with no disturbance every stable candidate gain
scores 1.0, choose_gain kept the first (the deadbeat gain), and the classical design's
maximal invariant set of that gain around the room centre was a +-3 cm cube, so the
classical MPC had to plan to end there. Now ties go to the smaller LQ cost, the classical
design takes the DARE gain and Z itself as terminal constraint, and a baseline whose
terminal set does not contain the reference's region is refused.
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from services.mpc.baselines import classical_selector, refuse_uncovered_reference
from services.mpc.controller import load_design
from services.mpc.gains import ackermann, choose_gain, closed_loop, lq_cost, lqr_gain, stage_weights
from services.mpc.invariant import robust_invariant
from services.mpc.model import AXIS_INPUT
from services.mpc.modesets import hover_point
from services.mpc.polytope import GeneratorSet, HPolytope
from services.mpc.reference import load_trajectory, reference_positions
from services.mpc.sets import axis_model, z_box

TRAJECTORIES = ("deploy/trajectories/hourglass.toml", "deploy/trajectories/spiral.toml")


@pytest.fixture(scope="module")
def classical(profile, config):
    return load_design(profile, config, "classical")


def weights(config, axis):
    return stage_weights((config.cost.q_pos[axis], config.cost.q_vel[axis]), config.cost.r_input[AXIS_INPUT[axis]])


def test_the_lqr_gain_solves_the_dare_and_beats_every_grid_gain(classical, config):
    am = classical.modes[0].axes[0]
    q_t, r = weights(config, 0)
    k, p = lqr_gain(am, q_t, r)
    assert np.allclose(p, solve_discrete_are(am.a_hat, am.b_hat[:, None], q_t, np.array([[r]])))
    grid = config.gains.pole_grid
    costs = [lq_cost(am, ackermann(am.a_hat, am.b_hat, (0.0, a, b)), q_t, r)
             for a, b in itertools.combinations_with_replacement(sorted(grid), 2)]
    assert lq_cost(am, k, q_t, r) <= min(costs) + 1e-9
    assert np.isclose(lq_cost(am, k, q_t, r), np.trace(p))


def test_tied_gains_go_to_the_smallest_lq_cost_not_to_the_deadbeat(classical, config):
    """No disturbance, no error: every stable gain leaves the whole range (score 1.0)."""
    am, axis = classical.modes[0].axes[0], 0
    lo, hi = z_box(config, axis)
    w = weights(config, axis)
    grid = config.gains.pole_grid
    k, score = choose_gain(am, GeneratorSet(()), (hi - lo) / 2, np.zeros(2), grid, weights=w)
    cands = [ackermann(am.a_hat, am.b_hat, (0.0, a, b))
             for a, b in itertools.combinations_with_replacement(sorted(grid), 2)]
    best = min(cands, key=lambda c: lq_cost(am, c, *w))
    deadbeat = cands[0]
    assert score == 1.0
    assert np.allclose(k, best) and not np.allclose(k, deadbeat)


def test_the_classical_design_takes_the_dare_gain_and_z_as_terminal_set(classical, config):
    for md in classical.modes:
        for axis, am in enumerate(md.axes):
            assert md.delta_s == 0.0
            assert np.allclose(md.gains[axis], lqr_gain(am, *weights(config, axis))[0])
    for (i, j), ps in classical.pairs.items():
        for axis, zf in enumerate(ps.terminal):
            lo, hi = zf.bounding_box()
            assert np.allclose((lo, hi), z_box(config, axis)), (i, j, axis)


@pytest.mark.parametrize("trajectory", TRAJECTORIES)
def test_every_classical_mode_covers_the_reference(classical, config, trajectory):
    pos = reference_positions(load_trajectory(trajectory))
    for md in classical.modes:
        refuse_uncovered_reference(classical, md.mode_id, pos)
        assert classical_selector(classical, config, md.mode_id, pos).allowed == [classical.modes.index(md)]


@pytest.mark.parametrize("trajectory", TRAJECTORIES)
def test_the_old_deadbeat_invariant_set_is_refused(classical, config, trajectory):
    """The old classical terminal set: the maximal invariant set of the first (deadbeat)
    grid gain around the hover point, inside Z_N (no disturbance)."""
    pos = reference_positions(load_trajectory(trajectory))
    old_pairs = {}
    for axis, am in enumerate(classical.modes[0].axes):
        k = ackermann(am.a_hat, am.b_hat, (0.0, 0.0, 0.0))
        lo, hi = z_box(config, axis)
        z_c = hover_point(config, axis)
        c0 = robust_invariant(closed_loop(am, k), GeneratorSet(()), lo - z_c, hi - z_c)
        old_pairs[axis] = HPolytope(c0.H, c0.h + c0.H @ z_c)
    old = classical.pairs[(0, 0)]
    saved = old.terminal
    old.terminal = [old_pairs[a] for a in range(3)]
    try:
        with pytest.raises(ValueError, match="does not contain the reference"):
            refuse_uncovered_reference(classical, classical.modes[0].mode_id, pos)
        north_lo, north_hi = old_pairs[0].bounding_box()
        assert north_hi[0] - north_lo[0] < 0.2     # the tiny set around the room centre
    finally:
        old.terminal = saved


def test_axis_model_of_the_classical_design_is_delay_free(classical):
    am = axis_model(classical.modes[0].model, 0)
    assert np.allclose(am.b1, 0.0)
