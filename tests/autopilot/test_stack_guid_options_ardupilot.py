"""GUID_OPTIONS on real ArduCopter firmware, the stack as processes: with thrust semantics
(ardupilot_thrust = "thrust") and the bridge NOT allowed to write GUID_OPTIONS, ArduCopter's
default 0 (a climb rate; the sim boots it with --wipe) disagrees: the bridge says so on
fcu/status, refuses `offboard` and `arm` with the fix in the reply, streams nothing, and
ArduCopter stays disarmed on the ground."""
from __future__ import annotations

import time
from pathlib import Path

from tests.autopilot.stack_harness import ROOT, stack_run
from tests.autopilot.test_firmware_boots import free_ardupilot_instance


def test_guid_options_mismatch_on_arducopter_refuses_offboard_and_arm(tmp_path: Path, ardupilot_sitl_bin: Path,
                                                                      capsys) -> None:
    bridge = tmp_path / "bridge.toml"
    text = (ROOT / "deploy" / "autopilots" / "ardupilot" / "bridge-fcu-estimate.toml").read_text()
    bridge.write_text(text.replace("ardupilot_set_guid_options = true", "ardupilot_set_guid_options = false"))

    def edit(stack: str) -> str:
        return stack.replace('"../autopilots/ardupilot/bridge-fcu-estimate.toml"', f'"{bridge}"')

    with stack_run("sitl-ardupilot-fcu.toml", tmp_path, free_ardupilot_instance(), ardupilot_sitl_bin, edit) as run:
        run.wait_ready()
        def guid_options_reported() -> bool:
            st = run.obs.last_status()
            return st is not None and "GUID_OPTIONS" in (st.message or "")
        assert run.obs.wait_until(guid_options_reported, 30.0), run.obs.last_status()
        replies = [run.command("offboard"), run.command("arm")]
        time.sleep(3.0)
        s = run.obs.last_status()
        assert s is not None, "no fcu/status"
        with capsys.disabled():
            print(f"\nArduCopter GUID_OPTIONS 0 vs thrust semantics: fcu/status {s.message!r}; replies "
                  f"{[(r.ok, r.message) for r in replies if r is not None]}; health flags {run.health['bridge'].flags}")
        for r in replies:
            assert r is not None and not r.ok and "GUID_OPTIONS" in r.message, r
        assert not s.armed and s.mode != "GUIDED_NOGPS", s
        assert "preflight_blocked" in run.health["bridge"].flags, run.health["bridge"]
        assert run.obs.altitude_m() < 0.05
