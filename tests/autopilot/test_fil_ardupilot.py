"""Real ArduCopter SITL flies our physics (firmware in the loop, `contractflight sim --backend
ardupilot-json`): the sim starts arducopter -I N --model JSON with copter.parm, copter-hexa.parm
and deploy/sitl/fil-ardupilot.parm and answers its JSON frames in lockstep; a pymavlink script on
SERIAL0 sets GUID_OPTIONS bit 3 (thrust is thrust), switches to GUIDED_NOGPS, arms, climbs to
1.5 m and holds it with SET_ATTITUDE_TARGET from ArduCopter's own range finder reading
(DISTANCE_SENSOR: our rng_1 through its driver) and climb rate (VFR_HUD: its EKF), then LANDs
until ArduCopter disarms itself. (Its EKF fuses GPS, so LOCAL_POSITION_NED exists, only ~40 s
after boot: longer than this test may take.) ArduCopter's ATTITUDE agrees with our physics' truth to
< 2 deg of tilt; the sim stops ArduCopter when it stops."""
from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.autopilot.test_firmware_boots import free_ardupilot_instance, port_free, read_param
from tests.sim.fil_harness import RANGE_AND_CLIMB, FilRun, armed, check_flight, climb_hold_land, fil_sim

mavlink = mavutil.mavlink
GUIDED_NOGPS, LAND = 20, 9
TARGET_D_M = -1.5
GUID_OPTIONS_THRUST = 8          # bit 3: SetAttitudeTarget interprets thrust as thrust



def set_param(run: FilRun, name: str, value: float, timeout_s: float = 10.0) -> float:
    """PARAM_SET, re-sent each second until the PARAM_VALUE echo; the value it reports."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        run.conn.mav.param_set_send(run.target_system, mavlink.MAV_COMP_ID_AUTOPILOT1, name.encode(), value,
                                    mavlink.MAV_PARAM_TYPE_REAL32)
        msg = run.recv("PARAM_VALUE", 1.0)
        if msg is not None and msg.param_id == name:
            return msg.param_value
    pytest.fail(f"no PARAM_VALUE echo of {name}")


def wait_armed_in_guided_nogps(run: FilRun, timeout_s: float, texts: list[str]) -> float:
    """Level zero-thrust setpoints at 50 Hz; GUIDED_NOGPS and arm once a second until a
    HEARTBEAT says armed in GUIDED_NOGPS; the seconds it took (texts: its STATUSTEXTs)."""
    t0 = last = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        run.attitude_target(0.0, 0.0, 0.0, 0.0)
        if time.monotonic() - last > 1.0:
            last = time.monotonic()
            run.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED_NOGPS,
                        timeout_s=0.2)
            run.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=0.2)
        msg = run.recv(["HEARTBEAT", "STATUSTEXT"], 0.02)
        if msg is not None and msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
        elif msg is not None and armed(msg) and msg.custom_mode == GUIDED_NOGPS:
            return time.monotonic() - t0
    pytest.fail(f"ArduCopter did not arm in GUIDED_NOGPS; its texts: {texts[-15:]}")


def test_arducopter_flies_our_physics_in_guided_nogps(ardupilot_sitl_bin: Path) -> None:
    n = free_ardupilot_instance()
    json_port = 9002 + 10 * n
    assert port_free(socket.SOCK_DGRAM, json_port), f"UDP {json_port} (JSON physics of -I{n}) is taken"
    log: list[str] = []
    texts: list[str] = []
    args = ["--backend", "ardupilot-json", "--firmware", str(ardupilot_sitl_bin), "--firmware-instance", str(n),
            "--json-port", str(json_port)]
    with fil_sim(args, f"tcp:127.0.0.1:{5760 + 10 * n}", 1, log) as run:
        assert run.recv("HEARTBEAT", 60.0) is not None, "no HEARTBEAT from ArduCopter:\n" + "\n".join(log[-30:])
        run.message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 50.0)
        run.message_interval(mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR, 50.0)
        run.message_interval(mavlink.MAVLINK_MSG_ID_VFR_HUD, 50.0)
        assert set_param(run, "GUID_OPTIONS", GUID_OPTIONS_THRUST) == GUID_OPTIONS_THRUST
        hover_param = read_param(run.conn, 1, "MOT_THST_HOVER", 10.0)   # fil-ardupilot.parm's value
        assert hover_param is not None
        hover = hover_param.param_value
        arm_s = wait_armed_in_guided_nogps(run, 45.0, texts)
        flight = climb_hold_land(run, hover, TARGET_D_M, (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LAND), arm_s,
                                 RANGE_AND_CLIMB)
        learned = read_param(run.conn, 1, "MOT_THST_HOVER", 5.0)
    held = flight.held_z_m[len(flight.held_z_m) // 2:]
    steady = hover + 0.12 * (sum(held) / len(held) - TARGET_D_M)   # the PD's thrust at its steady state
    print("\n" + flight.summary("ArduCopter") + f"; hover throttle {steady:.3f} (PD steady state), MOT_THST_HOVER "
          f"after flight {learned.param_value if learned else float('nan'):.3f}; texts before arming: "
          f"{sorted(t for t in set(texts) if t.startswith('Arm'))}")
    check_flight(flight, TARGET_D_M, log)


def test_arducopter_reboot_by_the_sim_restarts_its_clock_in_lockstep(ardupilot_sitl_bin: Path) -> None:
    """`cmd sim firmware_reboot`: ArduCopter ends and starts again (its stored parameters kept);
    its first servo frame (frame_count from 0) starts a new JSON epoch, so its time since boot
    restarts at 0 s while our world goes on; GUID_OPTIONS set before the reboot is still set."""
    n = free_ardupilot_instance()
    json_port = 9002 + 10 * n
    log: list[str] = []
    args = ["--backend", "ardupilot-json", "--firmware", str(ardupilot_sitl_bin), "--firmware-instance", str(n),
            "--json-port", str(json_port)]
    with fil_sim(args, f"tcp:127.0.0.1:{5760 + 10 * n}", 1, log) as run:
        assert run.recv("HEARTBEAT", 60.0) is not None, "no HEARTBEAT from ArduCopter:\n" + "\n".join(log[-30:])
        run.message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 10.0)
        assert set_param(run, "GUID_OPTIONS", GUID_OPTIONS_THRUST) == GUID_OPTIONS_THRUST
        before = None
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            before = run.recv("ATTITUDE", 1.0) or before
        assert before is not None
        time.sleep(2.0)                      # ArduPilot saves a parameter to its eeprom in the background
        run.sim_command("firmware_reboot")
        rebooted = None
        end = time.monotonic() + 45.0
        while rebooted is None and time.monotonic() < end:
            msg = run.recv("ATTITUDE", 1.0)
            if msg is not None and msg.time_boot_ms < before.time_boot_ms - 2000:
                rebooted = msg
            elif msg is None:
                run.message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 10.0)
        assert rebooted is not None, "ArduCopter did not come back:\n" + "\n".join(log[-30:])
        kept = read_param(run.conn, 1, "GUID_OPTIONS", 10.0)
    text = "\n".join(log)
    assert "ArduPilot restarted" in text and text.count("firmware pid") == 2
    assert kept is not None and kept.param_value == GUID_OPTIONS_THRUST
    print(f"\nArduCopter reboot: ATTITUDE time_boot_ms {before.time_boot_ms} -> {rebooted.time_boot_ms}")
