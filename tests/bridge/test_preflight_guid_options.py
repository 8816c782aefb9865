"""Pre-flight checks the bridge refuses to skip (issue 10; bridge/param_sync.py), in lockstep:
ArduPilot's GUID_OPTIONS is read at every connection and must match the configured thrust
semantics; on a mismatch the bridge streams nothing, refuses arm and offboard and says why
(fcu/status.message, the health flag), and never writes GUID_OPTIONS unless told to.
ATC_ANGLE_BOOST must match ardupilot_angle_boost when the autopilot has it. The same refusal
over a real TCP socket against the sim's ArduPilot (no wall-clock speed asserted)."""
from __future__ import annotations

from typing import Any

import msgspec

from bridge.config import BridgeConfig, SetpointConfig
from bridge.link import mavlink
from tests.bridge.harness import bridge_config, running_bridge, running_sim, wait_until
from tests.bridge.lockstep_harness import lockstep_bridge, lockstep_config, lockstep_sim_bridge

ARDU = dict(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mode="STABILIZE")


def _with_setpoint(**kw: Any) -> BridgeConfig:
    return msgspec.structs.replace(lockstep_config(stale_after_s=5.0), setpoint=SetpointConfig(**kw))


def _targets(h: Any) -> list:
    return h.peer.messages("SET_ATTITUDE_TARGET")


def _params(h: Any) -> Any:
    """The bridge's ParamSync of the present connection."""
    assert h.node.fcu.params is not None
    return h.node.fcu.params


def test_thrust_semantics_against_the_sims_default_guid_options_refused_and_said_why():
    cfg = _with_setpoint(ardupilot_thrust="thrust")                     # the sim's GUID_OPTIONS is 0
    with lockstep_sim_bridge("ardupilot", cfg) as (stack, sim, bridge):
        assert bridge.fcu.params is not None
        why = bridge.fcu.params.blocked
        assert why.startswith("pre-flight: GUID_OPTIONS = 0 says the thrust field is a climb_rate")
        for verb in ("offboard", "arm"):
            r = stack.command("bridge", verb)
            assert r is not None and not r.ok and r.message == f"{verb} refused: {why}"
        stack.run_for(2.0)
        assert sim.autopilot.accepted_setpoints == 0 and not sim.autopilot.armed
        assert sim.autopilot.params["GUID_OPTIONS"] == 0.0                # never written
        assert "preflight_blocked" in bridge.health.flags()


def test_guid_options_is_read_again_at_every_connection():
    with lockstep_bridge(lockstep_config(stale_after_s=60.0), params={"GUID_OPTIONS": 0.0}, **ARDU) as h:
        assert _params(h).blocked == "" and h.command("offboard").ok   # climb_rate, bit 3 clear: agreed
        reads = len(h.peer.messages("PARAM_REQUEST_READ"))
        h.peer.cut = True                                               # the autopilot goes away ...
        h.run_for(4.0)
        h.peer.params["GUID_OPTIONS"] = 8.0                             # ... and comes back with bit 3 set
        h.peer.custom_mode = 0                                          # STABILIZE after its reboot
        h.peer.cut = False
        h.run_for(1.0)
        asked = [m.param_id for _, m in h.peer.messages("PARAM_REQUEST_READ")[reads:]]
        assert "GUID_OPTIONS" in asked                                   # re-read on the new connection
        assert "GUID_OPTIONS = 8" in _params(h).blocked and "GUID_OPTIONS = 8" in h.last_status().message
        n = len(_targets(h))
        r = h.command("offboard")
        assert not r.ok and "set ardupilot_thrust = 'thrust'" in r.message
        h.run_for(1.0)
        assert len(_targets(h)) == n                                     # nothing streamed
        assert not h.peer.messages("PARAM_SET")


def test_guid_options_unanswered_keeps_the_bridge_silent_and_is_asked_for_again():
    with lockstep_bridge(params={}, **ARDU) as h:                        # the peer has no GUID_OPTIONS
        assert _params(h).blocked.startswith("pre-flight: GUID_OPTIONS not read yet")
        h.run_for(5.0)
        asked = [m for _, m in h.peer.messages("PARAM_REQUEST_READ") if m.param_id == "GUID_OPTIONS"]
        assert len(asked) >= 6                                           # never given up
        assert not h.command("offboard").ok and not _targets(h)


def test_angle_boost_must_match_when_the_autopilot_has_it():
    cfg = _with_setpoint(ardupilot_thrust="thrust")                     # ardupilot_angle_boost = true
    with lockstep_bridge(cfg, params={"GUID_OPTIONS": 8.0, "ATC_ANGLE_BOOST": 0.0}, **ARDU) as h:
        assert "ATC_ANGLE_BOOST = 0 but ardupilot_angle_boost = true" in _params(h).blocked
        assert "compensated never" in _params(h).blocked
    with lockstep_bridge(cfg, params={"GUID_OPTIONS": 8.0, "ATC_ANGLE_BOOST": 1.0}, **ARDU) as h:
        assert _params(h).blocked == "" and not h.node.fcu.mapper.tilt_compensation
    off = _with_setpoint(ardupilot_thrust="thrust", ardupilot_angle_boost=False)
    with lockstep_bridge(off, params={"GUID_OPTIONS": 8.0}, **ARDU) as h:   # no ATC_ANGLE_BOOST: config taken
        h.run_for(4.0)
        assert _params(h).blocked == "" and h.node.fcu.mapper.tilt_compensation
        assert "ATC_ANGLE_BOOST" in _params(h).failed


def test_the_refusal_over_tcp_against_the_ardupilot_sim():
    with running_sim("ardupilot") as (sim, ep, url):                   # GUID_OPTIONS 0: climb rate
        cfg = bridge_config(url)
        cfg = msgspec.structs.replace(cfg, setpoint=SetpointConfig(ardupilot_thrust="thrust"))
        with running_bridge(cfg) as h:
            assert wait_until(lambda: "GUID_OPTIONS = 0" in h.last_status().message, 15)
            r = h.command("offboard", timeout_s=10)
            assert r is not None and not r.ok and "set GUID_OPTIONS bit 3 (8) on the autopilot" in r.message
            assert sim.autopilot.accepted_setpoints == 0 and sim.autopilot.params["GUID_OPTIONS"] == 0.0
