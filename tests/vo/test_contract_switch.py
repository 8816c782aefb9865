"""The one contract switch rule (services/vo/contract_switch.py), and the VO and the injected
estimator following it frame for frame from the same Contracts."""
from __future__ import annotations

import numpy as np
import pytest

from schemas.messages import GroundTruth
from schemas.profile import load_profile
from services.vo.contract_switch import ContractSwitch
from services.vo.contract_vo import ContractVo, VoFrame
from services.vo.injected import InjectedEstimator
from services.vo.vo_config import modes_from_profile

SIM_PROFILE = "deploy/profiles/sim-vo.toml"


def test_a_contract_applies_from_its_frame_on_and_not_before():
    s = ContractSwitch(0, {0, 1, 2})
    s.request(2, from_frame_seq=3)
    assert [s.mode_for(k) for k in range(6)] == [0, 0, 0, 2, 2, 2]
    assert s.switches == 1 and s.pending is None


def test_a_contract_for_a_past_frame_applies_at_the_next_frame():
    s = ContractSwitch(1, {0, 1})
    assert s.mode_for(10) == 1
    s.request(0, from_frame_seq=4)
    assert s.mode_for(11) == 0


def test_the_newest_contract_replaces_one_not_yet_applied():
    s = ContractSwitch(0, {0, 1, 2})
    s.request(1, from_frame_seq=5)
    s.request(2, from_frame_seq=7)
    assert [s.mode_for(k) for k in range(4, 9)] == [0, 0, 0, 2, 2]
    assert s.switches == 1


def test_a_contract_for_the_current_mode_is_no_switch():
    s = ContractSwitch(1, {0, 1})
    s.request(1, from_frame_seq=0)
    assert s.mode_for(0) == 1 and s.switches == 0 and s.pending is None


def test_an_unknown_mode_is_refused_and_leaves_the_pending_contract():
    with pytest.raises(KeyError):
        ContractSwitch(5, {0, 1})
    s = ContractSwitch(0, {0, 1})
    s.request(1, from_frame_seq=2)
    with pytest.raises(KeyError):
        s.request(9)
    assert s.pending == (1, 2)


def test_vo_and_injected_estimator_switch_on_the_same_frames(flight_short):
    profile = load_profile(SIM_PROFILE)
    ids = [m.id for m in profile.modes]
    first = flight_short.frames[0]
    vo = ContractVo(flight_short.camera, modes_from_profile(profile), initial_mode=ids[0],
                    initial_position_ned_m=first.truth_position_ned_m)
    injected = InjectedEstimator(profile, np.random.default_rng(0), initial_mode=ids[0])
    contracts = {2: (ids[1], 4), 5: (ids[2], 5), 7: (ids[3], 9), 8: (ids[0], 10)}  # at frame: (mode, from)
    got_vo, got_injected = [], []
    for k, f in enumerate(flight_short.frames[:12]):
        if k in contracts:
            vo.request_mode(*contracts[k])
            injected.request_mode(*contracts[k])
        got_vo.append(vo.process(VoFrame(image=f.image, stamp_ns=f.stamp_ns, frame_seq=k, q_wxyz=f.q_wxyz,
                                         range_m=f.range_m)).mode_id)
        est = injected.on_truth(GroundTruth(stamp_ns=f.stamp_ns, position_ned_m=tuple(f.truth_position_ned_m),
                                            velocity_ned_mps=tuple(f.truth_velocity_ned_mps), q_wxyz=f.q_wxyz))
        assert est is not None and est.frame_seq == k
        got_injected.append(est.mode_id)
    expected = [ids[0]] * 4 + [ids[1]] + [ids[2]] * 5 + [ids[0]] * 2  # frame 7's contract replaced at 8
    assert got_vo == got_injected == expected
    assert vo.stats.mode_switches == 3
