"""A boot-time mode reset on real ArduCopter firmware, the stack as processes
(deploy/stacks/sitl-ardupilot-fcu.toml): `offboard` from the first moment the bridge lets it
(discovery done, GUID_OPTIONS read), while ArduCopter is still booting. ArduCopter ACKs
GUIDED_NOGPS and reports it, then resets the mode when it first reads its RC mode switch
(RC_Channel::read_mode_switch; SITL's RC defaults put it on STABILIZE). The bridge must see
the reset in the HEARTBEAT and say so (bridge/mode_watch.py, fcu/status.message), report
offboard false, refuse `takeoff` (not in its offboard mode) and stream nothing that flies:
the vehicle stays on the ground.

ArduCopter does not always reset: in this stack it boots only once the bridge has connected
(SERIAL0 waits), so its RC may be read before the bridge's first `offboard` (measured: offboard
accepted 0.1 s after the link, no reset within 8 s). Then the test makes the same change itself,
as an RC mode switch or a second ground station would: STABILIZE over SERIAL1 (TCP 5762 + 10 N),
and the bridge must detect that one. The print says which it was."""
from __future__ import annotations

import time
from pathlib import Path

from pymavlink import mavutil

from tests.autopilot.stack_harness import stack_run
from tests.autopilot.test_firmware_boots import free_ardupilot_instance

STABILIZE = 0   # ArduCopter custom mode


def set_mode_from_a_second_gcs(port: int, custom_mode: int) -> None:
    """MAV_CMD_DO_SET_MODE from a ground station of the test's own on SERIAL1."""
    gcs = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=250)
    try:
        gcs.wait_heartbeat(timeout=10)
        for _ in range(3):
            gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                      mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, 0, 0, 0, 0, 0)
            if gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=2) is not None:
                return
    finally:
        gcs.close()

WATCH_S = 8.0   # after the first offboard acceptance: ArduCopter's reset comes ~1.5 s into its boot


def test_a_mode_change_arducopter_makes_by_itself_is_detected_and_not_flown(tmp_path: Path, ardupilot_sitl_bin: Path,
                                                                        capsys) -> None:
    n = free_ardupilot_instance()
    with stack_run("sitl-ardupilot-fcu.toml", tmp_path, n, ardupilot_sitl_bin) as run:
        assert run.obs.wait_until(lambda: (s := run.obs.last_status()) is not None and s.connected, 90.0, 0.02), \
            run.log_tail()
        t0, accepted, tries = time.monotonic(), None, []
        while accepted is None and time.monotonic() - t0 < 30.0:
            reply = run.command("offboard")
            tries.append(reply and reply.message)
            if reply is not None and reply.ok:
                accepted = time.monotonic() - t0
            else:
                time.sleep(0.1)
        assert accepted is not None, tries[-5:]
        assert run.obs.wait_until(lambda: (s := run.obs.last_status()) is not None and s.offboard, 5.0)
        n0 = len(run.obs.status)
        by = "boot-time reset"
        if not run.obs.wait_until(lambda: (s := run.obs.last_status()) is not None and not s.offboard, WATCH_S):
            by = "a second ground station (no boot-time reset came)"
            set_mode_from_a_second_gcs(5762 + 10 * n, STABILIZE)
            run.obs.wait_until(lambda: (s := run.obs.last_status()) is not None and not s.offboard, 10.0)
        time.sleep(1.0)
        modes = [s.mode for s in run.obs.status[n0:]]
        notes = [s.message for s in run.obs.status[n0:] if "not asked for" in s.message]
        takeoff = run.command("takeoff", 3.0)
        end, height_m = run.obs.last_status(), run.obs.altitude_m()
        with capsys.disabled():
            print(f"\nArduCopter mode change by {by}: offboard accepted {accepted:.1f} s after the link "
                  f"({len(tries)} tries; first refusals {tries[:2]}); modes after it "
                  f"{[m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]}; bridge note {notes[:1]}; "
                  f"takeoff {takeoff and takeoff.message!r}")
    assert "GUIDED_NOGPS" in modes and modes[-1] != "GUIDED_NOGPS", ("the mode did not change", modes)
    assert notes and "GUIDED_NOGPS ->" in notes[0], notes
    assert end is not None and not end.offboard and not end.armed, end
    assert takeoff is not None and not takeoff.ok, takeoff
    assert height_m < 0.05, height_m
