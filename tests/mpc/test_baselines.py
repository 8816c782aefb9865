"""The robust design's terminal set against the reference: the invariant Z_f of mode 0 does
not contain the hourglass's or the spiral's hover region (so that baseline would be
refused, and the study with and without Z_f is needed); with terminal = "none" the
terminal constraint is the pair's Z_N box, which contains it."""
from __future__ import annotations

import msgspec
import numpy as np
import pytest

from services.mpc.baselines import refuse_uncovered_reference
from services.mpc.controller import load_design
from services.mpc.reference import load_trajectory, reference_positions

TRAJECTORIES = ("deploy/trajectories/hourglass.toml", "deploy/trajectories/spiral.toml")


@pytest.fixture(scope="module")
def no_terminal(profile, config):
    return load_design(profile, msgspec.structs.replace(config, terminal="none"), "robust")


@pytest.mark.parametrize("trajectory", TRAJECTORIES)
def test_mode_0s_invariant_terminal_set_misses_the_reference(invariant, no_terminal, trajectory):
    pos = reference_positions(load_trajectory(trajectory))
    with pytest.raises(ValueError, match="does not contain the reference"):
        refuse_uncovered_reference(invariant, invariant.modes[0].mode_id, pos)
    for md in no_terminal.modes:
        refuse_uncovered_reference(no_terminal, md.mode_id, pos)


def test_without_z_f_the_terminal_constraint_is_the_z_n_box(no_terminal):
    for (i, j), ps in no_terminal.pairs.items():
        for axis, zf in enumerate(ps.terminal):
            lo, hi = zf.bounding_box()
            assert np.allclose(lo, ps.lo[-1, axis]) and np.allclose(hi, ps.hi[-1, axis]), (i, j, axis)
