"""The failsafe that finishes (issue 10), in lockstep against the scripted peer
(tests/bridge/lockstep_harness.py), every instant exact: the safe mode is asked for again
until the autopilot REPORTS it; a link cut while armed latches the same chain, which ends
with the safe mode once the link is back; the level hover brakes against the last good
velocity estimate (bridge/brake.py), bounded in tilt and time."""
from __future__ import annotations

import math
from typing import Any

import pytest

from bridge.brake import Brake
from bridge.config import FailsafeConfig
from bridge.failsafe import LEVEL_HOVER, NONE, REQUEST_SAFE_MODE, Failsafe, FcuFacts
from bridge.link import mavlink
from schemas.frames import from_euler
from schemas.messages import QUALITY_LOST, StateEstimate
from tests.bridge.lockstep_harness import MS, LockstepBridge, lockstep_bridge, lockstep_config

TICK = 20 * MS
G = 9.80665


def _mode_requests(h: LockstepBridge, since_ns: int = 0) -> list[tuple[int, Any]]:
    """The first tries of DO_SET_MODE the peer received (retries have confirmation > 0)."""
    return [(t, m) for t, m in h.peer.messages("COMMAND_LONG")
            if m.command == mavlink.MAV_CMD_DO_SET_MODE and m.confirmation == 0 and t >= since_ns]


def _targets(h: LockstepBridge, since_ns: int = 0) -> list[tuple[int, Any]]:
    return [(t, m) for t, m in h.peer.messages("SET_ATTITUDE_TARGET") if t >= since_ns]


def _fly_then_stop(h: LockstepBridge, seconds: float = 0.1) -> None:
    for _ in range(int(seconds / 0.02)):
        h.put(0.0, h.now_ns())
        h.run_for(0.02)


def test_safe_mode_is_asked_for_again_until_the_autopilot_reports_it():
    cfg = lockstep_config(stale_after_s=0.25, safe_mode_after_s=0.5, safe_mode_retry_s=1.0)
    with lockstep_bridge(cfg, follow_modes=False, flying=True) as h:  # ACKs, but stays in OFFBOARD
        _fly_then_stop(h)
        assert h.run_until(lambda: h.node.failsafe.active, 1.0)
        t_fs = h.node.failsafe.since_ns
        assert t_fs is not None
        h.run_until(lambda: len(_mode_requests(h)) == 3, 5.0)
        # ACKed at once; the next request 1 s after the tick that saw the answer
        assert [t - t_fs for t, _ in _mode_requests(h)] == [500 * MS, 1520 * MS, 2540 * MS]
        h.peer.follow_modes = True                                    # now the autopilot switches
        h.run_for(3.0)
        assert [t - t_fs for t, _ in _mode_requests(h)] == [500 * MS, 1520 * MS, 2540 * MS, 3560 * MS]
        assert h.node.fcu.ap.mode == "AUTO.LAND" and h.node.failsafe.safe_mode_reported
        assert h.node.failsafe.safe_mode_requests == 4


def test_unanswered_safe_mode_requests_continue_after_the_tracker_gives_up():
    cfg = lockstep_config(stale_after_s=0.25, safe_mode_after_s=0.5, safe_mode_retry_s=1.0)
    with lockstep_bridge(cfg, flying=True) as h:
        h.peer.ack_result = None                                      # commands go unanswered
        _fly_then_stop(h)
        assert h.run_until(lambda: h.node.failsafe.active, 1.0)
        t_fs = h.node.failsafe.since_ns
        assert t_fs is not None
        h.run_for(9.0)
        # 3 tries 1 s apart (command_timeout_s), given up at +3 s, the next request 1 s after that tick
        assert [t - t_fs for t, _ in _mode_requests(h)] == [500 * MS, 4520 * MS, 8540 * MS]
        assert h.node.failsafe.reason == "stale_setpoint" and not h.node.failsafe.safe_mode_reported


def test_a_link_cut_while_armed_latches_the_chain_and_the_safe_mode_follows_the_link_back():
    cfg = lockstep_config(stale_after_s=60.0, safe_mode_after_s=0.5)
    with lockstep_bridge(cfg, flying=True) as h:
        _fly_then_stop(h)
        t_hb = h.node.fcu.ap.last_heartbeat_ns
        assert t_hb is not None
        h.peer.cut = True                                             # nothing either way
        h.run_for(4.0)
        t_fs = ((t_hb + 3000 * MS) // TICK + 1) * TICK                # the first tick > connection_timeout_s
        assert h.node.failsafe.reason == "link_lost" and h.node.failsafe.since_ns == t_fs
        assert h.last_status().failsafe == "link_lost" and not h.last_status().connected
        h.run_for(6.0)                                                # a 10 s cut
        h.peer.cut = False
        t_back = h.now_ns()
        h.put(0.3, h.now_ns())                                        # the MPC again: latched, not streamed
        assert h.run_until(lambda: h.node.failsafe.safe_mode_reported, 5.0)
        assert h.peer.custom_mode == h.node.fcu.ap.custom_mode and h.node.fcu.ap.mode == "AUTO.LAND"
        assert all(abs(m.q[1]) < 1e-9 for _, m in _targets(h, t_back))
        assert h.node.failsafe.reason == "link_lost"                  # latched until reset
        assert h.command("reset_failsafe").ok and h.node.failsafe.reason == ""   # the link is back


def _estimate(stamp_ns: int, v_ne: tuple[float, float], quality: int = 0) -> StateEstimate:
    return StateEstimate(stamp_ns=stamp_ns, position_ned_m=(0.0, 0.0, -1.0), velocity_ned_mps=(*v_ne, 0.0),
                         covariance=[0.0] * 36, quality=quality)


def test_the_level_hover_brakes_against_the_last_good_velocity_for_a_bounded_time():
    cfg = lockstep_config(stale_after_s=0.25, safe_mode_after_s=10.0, level_hover_max_s=10.0)
    with lockstep_bridge(cfg, flying=True) as h:
        est = h.stack.bus.publisher(StateEstimate)
        _fly_then_stop(h)
        t_est = h.now_ns() - 30 * MS
        est.put(_estimate(t_est, (0.4, -0.2)))                        # drifting north-west
        est.put(_estimate(t_est + MS, (9.0, 9.0), quality=QUALITY_LOST))   # not good: not used
        assert h.run_until(lambda: h.node.failsafe.active, 1.0)
        t_fs = h.node.failsafe.since_ns
        assert t_fs is not None
        h.run_for(4.0)
        hover = dict(_targets(h, t_fs))
        k = cfg.failsafe.brake_gain_per_s
        for t in (t_fs, t_fs + 1000 * MS, t_fs + 3000 * MS):
            decay = -k * math.exp(-k * (t - t_est) / 1e9)
            pitch = -math.atan(decay * 0.4 / G)                       # yaw 0: forward = north
            roll = math.atan(decay * -0.2 * math.cos(pitch) / G)
            assert pitch > 0.0 and roll > 0.0                         # nose up and right wing down: brakes
            assert hover[t].q == pytest.approx(from_euler(roll, pitch, 0.0), abs=1e-6)
            assert hover[t].thrust == pytest.approx(h.node.fcu.mapper.hover_thrust / (math.cos(roll) * math.cos(pitch)),
                                                    rel=1e-6)        # PX4: the tilt compensated here
        after = hover[t_fs + 3000 * MS + TICK]
        assert after.q[1:3] == pytest.approx((0.0, 0.0), abs=1e-9)   # brake_max_s: level


def test_brake_core_bounds():
    cfg = FailsafeConfig(brake_gain_per_s=2.0, brake_max_tilt_rad=0.1, brake_max_s=1.0, brake_estimate_max_age_s=0.5)
    b = Brake(cfg, G)
    assert b.tilt(0, 0, 0.0) == (0.0, 0.0)                            # no estimate yet
    b.on_estimate(_estimate(0, (5.0, 0.0)))
    assert b.tilt(0, None, 0.0) == (0.0, 0.0)                         # no failsafe
    roll, pitch = b.tilt(0, 0, 0.0)
    assert (roll, pitch) == (0.0, pytest.approx(0.1))                 # clamped to brake_max_tilt_rad
    roll, pitch = b.tilt(0, 0, math.pi / 2)                           # heading east: the brake (south) is right
    assert roll == pytest.approx(0.1) and pitch == pytest.approx(0.0, abs=1e-12)
    assert b.tilt(1001 * MS, 0, 0.0) == (0.0, 0.0)                    # after brake_max_s
    assert b.tilt(0, 501 * MS, 0.0) == (0.0, 0.0)                     # the estimate was too old at the start
    b.on_estimate(_estimate(-MS, (0.0, 0.0)))                         # older than the last: ignored
    assert b.tilt(0, 0, 0.0)[1] == pytest.approx(0.1)


def test_failsafe_core_link_loss_only_when_armed_and_its_reset():
    def facts(connected: bool, armed: bool, mode: str = "OFFBOARD") -> FcuFacts:
        return FcuFacts(connected=connected, armed=armed, mode=mode, personality="px4")

    disarmed = Failsafe(FailsafeConfig(critical_services=[]))
    assert disarmed.update(0, facts(True, False)) == NONE
    assert disarmed.update(MS, facts(False, False)) == NONE             # a disarmed vehicle's link: no failsafe
    fs = Failsafe(FailsafeConfig(critical_services=[], safe_mode_after_s=0.5, safe_mode_retry_s=1.0))
    assert fs.update(0, facts(True, True)) == NONE
    assert fs.update(10 * MS, facts(False, True)) == LEVEL_HOVER and fs.reason == "link_lost"
    assert fs.update(510 * MS, facts(False, True)) == REQUEST_SAFE_MODE  # asked for into the cut
    assert fs.update(530 * MS, facts(False, True)) == LEVEL_HOVER       # one outstanding at a time
    ok, text = fs.reset()
    assert not ok and text == "refused: the autopilot link still lost (use argument 'force')"
    fs.on_safe_mode_answer(False, "no COMMAND_ACK after 3 tries")
    assert fs.update(3500 * MS, facts(False, True)) == LEVEL_HOVER      # the answer's tick: retry from here
    assert fs.update(4500 * MS, facts(False, True)) == REQUEST_SAFE_MODE
    assert fs.update(4520 * MS, facts(True, True, "AUTO.LAND")) == LEVEL_HOVER and fs.safe_mode_reported
    assert fs.reset() == (True, "failsafe link_lost cleared") and not fs.active
