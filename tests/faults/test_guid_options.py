"""The GUID_OPTIONS mismatch refused, on the SITL stack as processes with the sim's ArduPilot
(GUID_OPTIONS = 0: the thrust field is a climb rate) and a bridge configured for thrust
(ardupilot_thrust = "thrust"): offboard and arm are refused with the reason, nothing is
streamed to the autopilot, and the vehicle stays disarmed on the ground."""
from __future__ import annotations

import time

import pytest

from tests.faults.flight import ROOT, fault_stack, wait
from tests.faults.score import GROUND_M

pytestmark = pytest.mark.slow


def test_guid_options_mismatch_streams_nothing_and_refuses_offboard_and_arm(tmp_path, report):
    cfg = tmp_path / "bridge-thrust.toml"
    text = (ROOT / "deploy" / "bridge.toml").read_text()
    cfg.write_text(text.replace('ardupilot_thrust = "climb_rate"', 'ardupilot_thrust = "thrust"'))
    assert cfg.read_text() != text
    with fault_stack(tmp_path, personality="ardupilot", bridge_config=cfg) as fs:
        assert wait(lambda: (s := fs.rec.last_status()) is not None and s.connected and s.autopilot == "ardupilot",
                    30), fs.rec.last_status()
        assert wait(lambda: "GUID_OPTIONS" in fs.rec.last_status().message, 10), fs.rec.last_status()
        replies = {verb: fs.command("bridge", verb) for verb in ("offboard", "arm")}
        for verb, r in replies.items():
            assert r is not None and not r.ok and "GUID_OPTIONS" in r.message, (verb, r)
        time.sleep(2.0)
        s = fs.rec.last_status()
        report("GUID_OPTIONS mismatch (ArduPilot, bridge in thrust mode)", refused=[r.message[:90] for r in
               replies.values()], streamed=len(fs.relay.sent), armed=s.armed, health=fs.rec.health["bridge"].flags)
        assert fs.relay.sent == [], "SET_ATTITUDE_TARGET streamed despite the mismatch"
        assert not s.armed and not s.offboard
        assert max(-m.position_ned_m[2] for _t, m in fs.rec.truth) < GROUND_M
        assert "preflight_blocked" in fs.rec.health["bridge"].flags
