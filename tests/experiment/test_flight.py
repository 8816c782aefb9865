"""Lockstep flights of the stack's real nodes (deploy/stacks/lockstep-injected.toml: sim,
bridge with its LET scheduler over in-process MAVLink, truth-injected contract estimator,
UKF fusion, contract MPC): they track, respect X and U, score correctly, and the same
flight flown twice gives the same score bit for bit."""
from __future__ import annotations

import msgspec
import numpy as np
import pytest

from services.experiment.config import FlightConfig, Setting, default_grid
from services.experiment.flight import Flight, fly
from services.experiment.metrics import WALL_CLOCK_FIELDS, j_true, without_wall_clock


@pytest.fixture(scope="module")
def rampc_flight():
    return fly(Setting(controller="rampc", alpha=0.0), FlightConfig())


def test_rampc_flies_the_hourglass_within_centimetres_and_inside_x_and_u(rampc_flight):
    """With deploy/mpc.toml's weights (R = 4 on tilt: the attitude loop lags ~0.15 s)
    measured rms 1.4 cm (1.3 cm with the old hand-built wiring and its PD take-off). With R = 1 the MPC
    excited that lag: rms 10.6 cm."""
    score, log = rampc_flight
    assert score.steps == 290  # 14 s reference + 0.5 s hover at 20 Hz
    assert score.violations == 0 and score.late == 0
    assert score.rms_pos_m < 0.06 and score.max_pos_m < 0.15
    assert score.fallbacks == 0


def test_j_true_is_equation_eight_on_the_true_state(rampc_flight):
    score, log = rampc_flight
    a = log.arrays()
    q = np.array([4, 4, 4, 1, 1, 1.0])  # deploy/mpc.toml [cost]
    r = np.array([4, 4, 0.05])
    manual = sum((x - xr) @ np.diag(q) @ (x - xr) + u @ np.diag(r) @ u
                 for x, xr, u in zip(a["x_true"], a["x_ref"], a["u"], strict=True)) / (len(a["t_s"]) * 0.05)
    assert score.j_true == pytest.approx(manual, rel=1e-9)
    assert j_true(a["x_true"], a["x_true"], np.zeros_like(a["u"]), q, r, 0.05) == 0.0


def test_energy_counts_power_times_delta_of_each_frame(rampc_flight):
    score, log = rampc_flight
    power = {0: 0.778, 1: 0.862, 2: 0.870, 3: 0.951}
    delta = {0: 0.024, 1: 0.030, 2: 0.034, 3: 0.038}
    assert score.energy_j == pytest.approx(sum(power[m] * delta[m] for m in log.mode))


def test_a_higher_alpha_buys_less_estimator_energy_with_cheaper_modes(rampc_flight):
    """The report's qualitative claim (Tables II-V): raising alpha moves time to the cheap
    modes and lowers estimator energy. (Its "mode 0 always at alpha = 1" does NOT hold in
    our closed loop: see the experiment report; about half the time goes to mode 2.)"""
    low, _ = rampc_flight
    high, _ = fly(Setting(controller="rampc", alpha=1.0), FlightConfig())
    assert high.energy_j < 0.95 * low.energy_j
    assert high.mode_fraction[0] > low.mode_fraction[0] + 0.2
    assert high.violations == 0


def test_the_grid_has_both_baselines_at_every_mode_and_every_alpha():
    grid = default_grid()
    assert sum(s.controller == "fixed_rmpc" for s in grid) == 4
    assert sum(s.controller == "classical" for s in grid) == 4
    for c in ("rampc", "sampc", "error_aware"):
        assert sorted(s.alpha for s in grid if s.controller == c) == [0.0, 0.001, 0.01, 0.1, 1.0]


SHORT = FlightConfig(trajectory="deploy/trajectories/hourglass.toml", takeoff_s=2.0, settle_s=0.5, extra_s=0.0,
                     time_scale=2.0, seed=4)


def test_the_same_lockstep_flight_flown_twice_scores_the_same_bit_for_bit():
    """Only the wall-clock figures (MPC solve time) may differ; every setpoint, estimate and
    truth sample, and so every score, is the same: the stack's executor is deterministic."""
    first, second = (Flight(Setting(controller="rampc", alpha=0.01), SHORT) for _ in range(2))
    a, b = first.run(), second.run()
    assert msgspec.msgpack.encode(without_wall_clock(a)) == msgspec.msgpack.encode(without_wall_clock(b))
    assert a.steps == first.n_scored and a.steps > 100
    for key, la in first.log.arrays().items():
        if key != "solve_ms":
            np.testing.assert_array_equal(la, second.log.arrays()[key], err_msg=key)
    sp_a = [msgspec.msgpack.encode(first.recorder.setpoints[k]) for k in sorted(first.recorder.setpoints)]
    sp_b = [msgspec.msgpack.encode(second.recorder.setpoints[k]) for k in sorted(second.recorder.setpoints)]
    assert sp_a == sp_b
    assert set(WALL_CLOCK_FIELDS) == {"mean_solve_ms", "vo_compute_p50_ms", "vo_compute_max_ms"}
