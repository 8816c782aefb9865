"""A mode's fused contract from flights' fused-error figures (services/profiler/fused_profile.py),
and the profile file carrying it (schemas/profile.py)."""
from __future__ import annotations

import math

import msgspec
import pytest

from schemas.profile import dump_profile, load_profile, profile_from_dict
from services.experiment.fused_error import FusedErrorFigures
from services.profiler.fused_profile import fused_contract, with_fused


def figures(steps: int, peak: float, sq: float, inc: float) -> FusedErrorFigures:
    v = (peak, peak / 2, peak / 4)
    return FusedErrorFigures(steps=steps, pos_max_m=v, vel_max_mps=v, pos_sq_sum_m2=(sq, sq, sq),
                             vel_sq_sum_m2ps2=(sq, sq, sq), pos_increment_max_m=(inc, inc, inc),
                             vel_increment_max_mps=(inc, inc, inc))


def test_bounds_are_margin_times_the_largest_and_stds_the_pooled_rms():
    c = fused_contract([figures(100, 0.02, 0.01, 0.004), figures(300, 0.03, 0.03, 0.002)], margin=1.5)
    assert c.steps == 400
    assert c.epsilon_m == pytest.approx((0.045, 0.0225, 0.01125))
    assert c.increment_vel_mps == pytest.approx((0.006,) * 3)
    assert c.sigma_m == pytest.approx((math.sqrt(0.04 / 400),) * 3)


def test_no_steps_is_refused():
    with pytest.raises(ValueError, match="no flight"):
        fused_contract([figures(0, 0.0, 0.0, 0.0)])


def test_the_contract_round_trips_through_the_profile_file(tmp_path):
    profile = load_profile("deploy/profiles/paper-odroid-svo.toml")
    bare = msgspec.structs.replace(profile, modes=[msgspec.structs.replace(m, fused=None) for m in profile.modes])
    assert "[modes.fused]" not in dump_profile(bare)   # TOML has no null: left out
    c = fused_contract([figures(10, 0.02, 0.001, 0.003)])
    made = with_fused(bare, {bare.modes[1].id: c}, "test flights")
    path = tmp_path / "p.toml"
    path.write_text(dump_profile(made))
    back = load_profile(path)
    assert back.modes[1].fused == c and back.modes[0].fused is None
    assert back.fused_measurement == "test flights"
    with pytest.raises(KeyError, match="no mode"):
        with_fused(bare, {99: c}, "")


def test_a_negative_fused_bound_names_the_field():
    data = msgspec.to_builtins(load_profile("deploy/profiles/paper-odroid-svo.toml"))
    data["modes"][0]["fused"]["epsilon_m"] = [-0.01, 0.01, 0.01]
    with pytest.raises(ValueError, match="epsilon_m"):
        profile_from_dict(data)
