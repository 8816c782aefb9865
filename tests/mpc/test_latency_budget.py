"""The downstream latency budget L (DESIGN.md §1, services/mpc/latency.py): every mode's plant
delay is delta_i + L. The MPC applies each setpoint at t_s + delta_i + L and discretises its
model at delta_i + L. In lockstep (the injected clock) fusion publishes the state of frame k
at the instant the estimate of frame k comes, the MPC answers at that instant, and the bridge
applies no setpoint late, with the injected estimator and with the real VO."""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import msgspec
import numpy as np
import pytest

from schemas.messages import AttitudeSetpoint, StateEstimate, VoEstimate
from services.experiment import flight as flight_module
from services.experiment.config import STACK_FOR_ESTIMATOR, FlightConfig, Setting
from services.experiment.flight import Flight
from services.mpc.cache import design_key
from services.mpc.controller import ContractController
from services.mpc.discretisation import discretise
from services.mpc.model import continuous_model
from services.mpc.modesets import build_design
from services.mpc.reference import MinJerkTrajectory

HOVER = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])


def _hover_reference() -> MinJerkTrajectory:
    return MinJerkTrajectory(np.array([0.0, 30.0]), np.array([[0.0, 0.0, -1.0]] * 2), np.zeros((2, 3)), "hover")


def test_the_shipped_budget_is_positive_and_fits_every_mode_in_the_frame(config, profile):
    assert config.downstream_latency_s > 0.0
    assert all(m.delta_s + config.downstream_latency_s < profile.frame_period_s for m in profile.usable_modes())


def test_apply_at_is_t_s_plus_delta_i_plus_l_for_every_mode(config, profile, robust):
    ctl = ContractController(config, profile, _hover_reference(), design=robust)
    l_ns = round(config.downstream_latency_s * 1e9)
    for k, mode in enumerate(profile.usable_modes()):
        t_s = 1_000_000_000 + k * 50_000_000
        out = ctl.step(HOVER, t_s, k, mode.id, np.zeros(3))
        assert out.setpoint is not None and out.setpoint.mode_id == mode.id
        assert out.setpoint.apply_at_ns == t_s + round(mode.delta_s * 1e9) + l_ns
        assert out.contract.delta_s == profile.mode(out.contract.mode_id).delta_s  # the contract stays delta


def test_the_prediction_model_of_every_mode_is_discretised_at_delta_i_plus_l(config, profile, robust):
    a_c, b_c = continuous_model(config.gravity_mps2)
    period = profile.frame_period_s
    for mode, md in zip(profile.usable_modes(), robust.modes, strict=True):
        tau = mode.delta_s + config.downstream_latency_s
        exact = discretise(a_c, b_c, period, tau)
        assert md.delta_s == tau and md.model.delta_s == tau
        np.testing.assert_array_equal(md.model.b1, exact.b1)
        np.testing.assert_array_equal(md.model.b2, exact.b2)
        assert not np.allclose(md.model.b1, discretise(a_c, b_c, period, mode.delta_s).b1)


def test_the_set_cache_is_keyed_by_the_budget(config, profile):
    other = msgspec.structs.replace(config, downstream_latency_s=config.downstream_latency_s + 0.001)
    assert design_key(profile, config, "robust") != design_key(profile, other, "robust")


def test_a_budget_that_pushes_a_mode_past_the_frame_is_refused_naming_the_mode(config, profile):
    slowest = max(profile.usable_modes(), key=lambda m: m.delta_s)
    too_long = msgspec.structs.replace(config, downstream_latency_s=profile.frame_period_s - slowest.delta_s)
    with pytest.raises(ValueError, match=f"mode {slowest.id}: delta \\+ downstream_latency_s"):
        build_design(profile, too_long, "robust")




def _fly_with_stack_times(estimator: str, monkeypatch) -> tuple[Flight, dict[type, list]]:
    """A short lockstep flight; every VoEstimate, frame StateEstimate and AttitudeSetpoint
    with the stack time it was published at."""
    got: dict[type, list] = {VoEstimate: [], StateEstimate: [], AttitudeSetpoint: []}
    stacks = []
    real = flight_module.LockstepStack.from_file

    def from_file(*a, **kw):
        stacks.append(real(*a, **kw))
        return stacks[-1]
    monkeypatch.setattr(flight_module.LockstepStack, "from_file", from_file)
    def tap(kind: type) -> Callable[[Any], None]:
        return lambda m: got[kind].append((stacks[0].now_ns(), m))
    short = FlightConfig(stack=STACK_FOR_ESTIMATOR[estimator], takeoff_s=3.0, settle_s=1.5, extra_s=0.0,
                         time_scale=2.0)
    flight = Flight(Setting(controller="rampc", alpha=0.0), short, taps=[(t, tap(t)) for t in got])
    flight.run()
    got[StateEstimate] = [(t, m) for t, m in got[StateEstimate] if m.kind == "frame"]
    return flight, got


@pytest.mark.parametrize("estimator", ["injected", "vo"])
def test_in_lockstep_fusion_does_not_wait_and_no_setpoint_is_late(estimator, monkeypatch):
    flight, got = _fly_with_stack_times(estimator, monkeypatch)
    released = {m.frame_seq: t for t, m in got[VoEstimate]}
    states = {m.frame_seq: t for t, m in got[StateEstimate]}
    assert len(states) > 100
    # fusion: the state of frame k at the very instant the estimate of frame k came (no IMU wait)
    assert all(t == released[k] for k, t in states.items())
    if estimator == "injected":   # the injected estimator releases at exactly t_s + delta_i
        assert all(t == m.stamp_ns + round(flight.profile.mode(m.mode_id).delta_s * 1e9) for t, m in got[VoEstimate])
    l_ns = round(flight.mpc_cfg.downstream_latency_s * 1e9)
    flown = [(t, sp) for t, sp in got[AttitudeSetpoint] if sp.frame_seq in states]
    assert len(flown) > 100
    for t, sp in flown:
        assert t == states[sp.frame_seq]   # the MPC answers at the state's instant
        assert sp.apply_at_ns == sp.stamp_ns + round(flight.profile.mode(sp.mode_id).delta_s * 1e9) + l_ns
        assert t < sp.apply_at_ns
    assert flight.recorder.fcu and flight.recorder.fcu[-1].late_setpoints == 0
