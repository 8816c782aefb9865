"""Real PX4 SITL flies our physics (firmware in the loop, `contractflight sim --backend px4-hil`):
the sim starts PX4 with our hexa airframe (services/sim/px4_airframe.py) and serves its simulator
port in lockstep; a pymavlink script, as a companion on PX4's offboard link, switches to
OFFBOARD, arms, climbs to 1.5 m and holds it with SET_ATTITUDE_TARGET from PX4's own
LOCAL_POSITION_NED, then lands with AUTO.LAND until PX4 disarms itself. PX4's ATTITUDE agrees
with our physics' truth to < 2 deg of tilt; the sim stops PX4 when it stops."""
from __future__ import annotations

import re
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.autopilot.test_firmware_boots import free_px4_instance
from tests.sim.fil_harness import FilRun, armed, check_flight, climb_hold_land, fil_sim

mavlink = mavutil.mavlink
PX4_OFFBOARD = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)   # DO_SET_MODE: main mode 6
PX4_AUTO_LAND = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 6)  # main 4 (AUTO), sub 6 (LAND)
HOVER = 0.49          # our MPC_THR_HOVER (px4_airframe: m g / (6 T_max))
TARGET_D_M = -1.5



def wait_armed_in_offboard(run: FilRun, timeout_s: float) -> float:
    """Stream level zero-thrust setpoints at 50 Hz, ask for OFFBOARD and arm once a second
    until a HEARTBEAT says armed; the seconds it took."""
    t0 = last = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        run.attitude_target(0.0, 0.0, 0.0, 0.0)
        if time.monotonic() - last > 1.0:
            last = time.monotonic()
            run.command(mavlink.MAV_CMD_DO_SET_MODE, *PX4_OFFBOARD, timeout_s=0.2)
            run.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=0.2)
        hb = run.recv("HEARTBEAT", 0.02)
        if hb is not None and armed(hb) and hb.custom_mode >> 16 & 0xFF == 6:
            return time.monotonic() - t0
    pytest.fail("PX4 did not arm in OFFBOARD")


def test_px4_flies_our_physics_in_offboard(px4_sitl_dir: Path) -> None:
    n = free_px4_instance()
    log: list[str] = []
    args = ["--backend", "px4-hil", "--firmware", str(px4_sitl_dir), "--firmware-instance", str(n),
            "--hil-port", str(4560 + n)]
    with fil_sim(args, f"udpin:127.0.0.1:{14540 + n}", n + 1, log) as run:
        assert run.recv("HEARTBEAT", 60.0) is not None, "no HEARTBEAT from PX4:\n" + "\n".join(log[-30:])
        run.message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 50.0)
        run.message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0)
        flight = climb_hold_land(run, HOVER, TARGET_D_M, PX4_AUTO_LAND, wait_armed_in_offboard(run, 40.0))
    print("\n" + flight.summary("PX4"))
    check_flight(flight, TARGET_D_M, log)


def test_px4_reboot_by_the_sim_reconnects_in_lockstep(px4_sitl_dir: Path) -> None:
    """`cmd sim firmware_reboot`: PX4 ends and starts again, connects to the same simulator port
    and its clock restarts (ATTITUDE.time_boot_ms from ~0) while our world goes on."""
    n = free_px4_instance()
    log: list[str] = []
    args = ["--backend", "px4-hil", "--firmware", str(px4_sitl_dir), "--firmware-instance", str(n),
            "--hil-port", str(4560 + n)]
    with fil_sim(args, f"udpin:127.0.0.1:{14540 + n}", n + 1, log) as run:
        first = run.recv("ATTITUDE", 60.0)
        assert first is not None, "no ATTITUDE from PX4:\n" + "\n".join(log[-30:])
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            before = run.recv("ATTITUDE", 1.0) or first
        run.sim_command("firmware_reboot")
        rebooted = None
        end = time.monotonic() + 40.0
        while rebooted is None and time.monotonic() < end:
            msg = run.recv("ATTITUDE", 1.0)
            if msg is not None and msg.time_boot_ms < before.time_boot_ms - 2000:
                rebooted = msg
        assert rebooted is not None, "PX4 did not come back:\n" + "\n".join(log[-30:])
        t = run.truth.latest()
    text = "\n".join(log)
    assert "connection 2" in text and len(set(re.findall(r"firmware pid (\d+)", text))) == 2
    assert t is not None and t.stamp_ns > 0
    print(f"\nPX4 reboot: ATTITUDE time_boot_ms {before.time_boot_ms} -> {rebooted.time_boot_ms}")
