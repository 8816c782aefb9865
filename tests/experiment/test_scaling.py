"""The sensitivity knobs of the experiment (services/experiment/scaling.py): --time-scale
flies the reference faster, --volume-scale shrinks the MPC's X; both 1 = today's flight.
Both reach the MPC node through its config (the stack's, with the setting's overrides)."""
from __future__ import annotations

import numpy as np
import pytest

from schemas.stack import load_toml_struct
from services.experiment.config import FlightConfig, Setting
from services.experiment.flight import Flight
from services.experiment.scaling import scaled_volume, time_scaled
from services.mpc.config import MpcConfig
from services.mpc.controller import ContractController
from services.mpc.reference import load_trajectory

RAMPC = Setting(controller="rampc", alpha=0.0)


@pytest.fixture(scope="module")
def default_flight():
    return Flight(RAMPC, FlightConfig())


def test_defaults_fly_the_file_reference_in_the_deploy_volume(default_flight):
    ref = load_trajectory(FlightConfig().trajectory)
    assert np.array_equal(default_flight.trajectory.times, ref.times)
    assert np.array_equal(default_flight.trajectory.velocities, ref.velocities)
    assert default_flight.mpc_cfg.volume == load_toml_struct("deploy/mpc.toml", MpcConfig).volume


def test_time_scale_multiplies_the_max_reference_speed_and_divides_the_duration(default_flight):
    fast = Flight(RAMPC, FlightConfig(time_scale=1.5))
    base = default_flight.trajectory
    assert fast.trajectory.duration_s == pytest.approx(base.duration_s / 1.5)
    assert fast.trajectory.max_speed_mps(0.001) == pytest.approx(1.5 * base.max_speed_mps(0.001), rel=1e-3)
    # the same path: p_S(t) = p(S t), v_S(t) = S v(S t)
    for t in (0.7, 3.1, 8.0):
        np.testing.assert_allclose(fast.trajectory.sample(t / 1.5), base.sample(t) * np.r_[1, 1, 1, 1.5, 1.5, 1.5],
                                   atol=1e-9)
    # the MPC node tracks the scaled reference: its config's trajectory file rebuilds it exactly
    given = load_trajectory(fast.mpc_cfg.trajectory)
    np.testing.assert_array_equal(given.times, fast.trajectory.times)
    np.testing.assert_array_equal(given.velocities, fast.trajectory.velocities)
    np.testing.assert_array_equal(given.positions, fast.trajectory.positions)


def test_volume_scale_shrinks_x_toward_its_centre_and_the_speed_limit(default_flight):
    small = Flight(RAMPC, FlightConfig(volume_scale=0.6))
    v, v0 = small.mpc_cfg.volume, default_flight.mpc_cfg.volume
    assert (v.north_min_m, v.north_max_m, v.east_min_m, v.east_max_m) == pytest.approx((-1.5, 1.5, -1.5, 1.5))
    assert (v.altitude_min_m + v.altitude_max_m) == pytest.approx(v0.altitude_min_m + v0.altitude_max_m)
    assert v.altitude_max_m - v.altitude_min_m == pytest.approx(0.6 * (v0.altitude_max_m - v0.altitude_min_m))
    assert v.speed_max_mps == pytest.approx(0.6 * v0.speed_max_mps)
    # the MPC node's tightened sets are built on the smaller X its config is given
    small_sets = ContractController(small.mpc_cfg, small.profile).design
    sets = ContractController(default_flight.mpc_cfg, default_flight.profile).design
    j = small_sets.modes[-1].mode_id, sets.modes[-1].mode_id
    assert small_sets.volume_m3(j[0]) < 0.6 ** 3 * sets.volume_m3(j[1]) * 1.01
    assert small_sets.pairs[(j[0], j[0])].hi[0, 0, 0] <= 1.5


def test_scale_one_returns_the_inputs_and_bad_scales_are_refused():
    ref = load_trajectory(FlightConfig().trajectory)
    vol = MpcConfig().volume
    assert time_scaled(ref, 1.0) is ref and scaled_volume(vol, 1.0) is vol
    with pytest.raises(ValueError):
        time_scaled(ref, 0.0)
    with pytest.raises(ValueError):
        scaled_volume(vol, 1.5)
