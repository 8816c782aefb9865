"""Lockstep flights of the stack with the real contract VO (deploy/stacks/lockstep-vo.toml:
the sim renders its downward camera, the camera ingest node forwards the frames, the VO
node estimates under the contracted mode with its compute time from its cost model,
fusion and the MPC fly on the sim-vo profile): a frame at every instant kT, each frame
processed in the mode the MPC contracted for it, the VO's flags and deadline misses
counted from what it published, and the flight repeats bit for bit.

What it does NOT show is good tracking: at twice the hourglass's speed (beyond the profiled
envelope) the VO loses track on ~20 of 140 frames, which the MPC cannot fly (no fused
state), and the vehicle leaves the volume on some steps; in some flights a loss outlasts
the bridge's stale-setpoint time (the bridge then fails safe and the score names it).
(Setpoints are no longer late here: fusion does not wait for the IMU sample after t_s,k and
apply_at = t_s,k + delta_k + L, DESIGN.md §1; tests/mpc/test_latency_budget.py.) Those are findings about the stack, not
about the wiring; the tests assert the mechanism."""
from __future__ import annotations

import msgspec
import numpy as np
import pytest

from schemas.messages import Contract
from services.experiment.config import STACK_FOR_ESTIMATOR, FlightConfig, Setting
from services.experiment.flight import Flight
from services.experiment.metrics import without_wall_clock
from services.mpc.phases import TAKEOFF_FLAG

VO_FLIGHT = FlightConfig(stack=STACK_FOR_ESTIMATOR["vo"], takeoff_s=3.0, settle_s=1.5, extra_s=0.0, time_scale=2.0)


@pytest.fixture(scope="module")
def vo_flight():
    contracts: list[Contract] = []
    flight = Flight(Setting(controller="rampc", alpha=0.0), VO_FLIGHT, taps=[(Contract, contracts.append)])
    score = flight.run()
    return flight, score, contracts


def test_the_vo_flight_flies_the_vo_profile_and_estimates_every_frame_instant_k_t(vo_flight):
    flight, score, _ = vo_flight
    assert flight.profile.name == "sim-vo" and score.estimator == "vo"
    period_ns = int(round(flight.profile.frame_period_s * 1e9))
    stamps = np.array([e.stamp_ns for e in flight.recorder.vo])
    assert len(stamps) > 100 and np.all(stamps % period_ns == 0)
    assert np.all(np.diff(stamps) == period_ns)  # one estimate per frame, none skipped
    assert [e.frame_seq for e in flight.recorder.vo] == list(range(len(stamps)))


def test_each_frame_ran_under_the_mode_the_mpc_contracted_for_it(vo_flight):
    flight, score, contracts = vo_flight
    in_force, i = flight.mpc_cfg.initial_mode, 0
    contracts = sorted(contracts, key=lambda c: c.from_frame_seq)
    checked = 0
    for est in flight.recorder.vo:
        while i < len(contracts) and contracts[i].from_frame_seq <= est.frame_seq:
            in_force, i = contracts[i].mode_id, i + 1
        # a contract for frame k is sent at frame k-1's estimate: in force once it came before frame k
        if i == 0 or contracts[i - 1].stamp_ns < est.stamp_ns:
            assert est.mode_id == in_force, (est.frame_seq, est.mode_id, in_force)
            checked += 1
    assert checked > 0.5 * len(flight.recorder.vo)
    assert set(flight.log.mode) <= {m.id for m in flight.profile.usable_modes()}


def test_vo_flags_and_deadline_misses_are_counted_over_the_scored_frames(vo_flight):
    flight, score, _ = vo_flight
    scored = flight.recorder.vo_since(flight.t0_ns)
    assert score.deadline_missed == sum(not e.deadline_met for e in scored)
    assert score.deadline_missed == sum(e.compute_time_s > e.deadline_s for e in scored)
    assert score.vo_degraded == sum(e.quality == 1 for e in scored)
    assert score.vo_lost == sum(e.quality == 2 for e in scored)
    assert score.vo_compute_p50_ms == pytest.approx(1e3 * np.median([e.compute_time_s for e in scored]))
    assert score.steps == len(flight.log.t_s) > 0
    # the MPC flies every frame fusion gives it a state for: a frame of the reference's time
    # it did not fly is one whose VO estimate was not fused (LOST), and the flight goes on
    # (the monitor's LOST rule moves the contract off a lost mode before the stale-setpoint
    # failsafe, though in some flights a loss outlasts the stale-setpoint time and the bridge
    # fails safe: the frames after the last flown one are then neither flown nor lost);
    # steps counts the frames flown
    status = flight.recorder.status
    ref = sorted(k for k, s in status.items() if TAKEOFF_FLAG not in s.flags)
    unflown = [k for k in range(ref[0], min(ref[0] + flight.n_scored, ref[-1] + 1)) if k not in status]
    assert all(k not in flight.recorder.estimates for k in unflown)
    assert score.vo_lost >= len(unflown)
    assert score.failsafe or score.steps == min(flight.n_scored, len(ref))


def test_the_vo_flight_repeats_bit_for_bit(vo_flight):
    """The VO's compute time comes from its cost model (deploy/vo/vo-lockstep.toml), so even
    its wall-clock score fields repeat."""
    flight, score, _ = vo_flight
    again = Flight(Setting(controller="rampc", alpha=0.0), VO_FLIGHT)
    second = again.run()
    assert msgspec.msgpack.encode(without_wall_clock(second)) == msgspec.msgpack.encode(without_wall_clock(score))
    assert [msgspec.msgpack.encode(e) for e in again.recorder.vo] == [msgspec.msgpack.encode(e) for e in
                                                                       flight.recorder.vo]
