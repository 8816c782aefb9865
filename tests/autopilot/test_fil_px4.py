"""Real PX4 SITL flies our physics (firmware in the loop, `contractflight sim --backend px4-hil`):
the sim starts PX4 with our hexa airframe (services/sim/px4_airframe.py) and serves its simulator
port in lockstep; a pymavlink script, as a companion on PX4's offboard link, switches to
OFFBOARD, arms, climbs to 1.5 m and holds it with SET_ATTITUDE_TARGET from PX4's own
LOCAL_POSITION_NED, then lands with AUTO.LAND until PX4 disarms itself. PX4's ATTITUDE agrees
with our physics' truth to < 2 deg of tilt; the sim stops PX4 when it stops."""
from __future__ import annotations

import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.autopilot.test_firmware_boots import free_px4_instance
from tests.sim.fil_harness import FilRun, fil_sim, firmware_pid, pid_alive

mavlink = mavutil.mavlink
PX4_OFFBOARD = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)   # DO_SET_MODE: main mode 6
PX4_AUTO_LAND = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 6)  # main 4 (AUTO), sub 6 (LAND)
HOVER = 0.49          # our MPC_THR_HOVER (px4_airframe: m g / (6 T_max))
TARGET_D_M = -1.5


def armed(hb) -> bool:
    return bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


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


def hold_altitude(run: FilRun, target_d_m: float, seconds: float) -> list[float]:
    """Altitude PD on PX4's LOCAL_POSITION_NED at 50 Hz; the truth z [m] of each step."""
    z, vz, out = 0.0, 0.0, []
    end = time.monotonic() + seconds
    next_t = time.monotonic()
    while time.monotonic() < end:
        msg = run.recv("LOCAL_POSITION_NED", max(0.0, next_t - time.monotonic()))
        if msg is not None:
            z, vz = msg.z, msg.vz
        if time.monotonic() >= next_t:
            next_t += 0.02
            thrust = min(0.8, max(0.2, HOVER + 0.12 * (z - target_d_m) + 0.10 * vz))
            run.attitude_target(0.0, 0.0, 0.0, thrust)
            t = run.truth.latest()
            if t is not None:
                out.append(t.position_ned_m[2])
    return out


def test_px4_flies_our_physics_in_offboard(px4_sitl_dir: Path) -> None:
    n = free_px4_instance()
    log: list[str] = []
    args = ["--backend", "px4-hil", "--firmware", str(px4_sitl_dir), "--firmware-instance", str(n),
            "--hil-port", str(4560 + n)]
    with fil_sim(args, f"udpin:127.0.0.1:{14540 + n}", n + 1, log) as run:
        assert run.recv("HEARTBEAT", 60.0) is not None, "no HEARTBEAT from PX4:\n" + "\n".join(log[-30:])
        run.message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 50.0)
        run.message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0)
        arm_s = wait_armed_in_offboard(run, 40.0)
        hold_altitude(run, TARGET_D_M, 6.0)                          # climb
        n_climb = len(run.pairs)
        held = hold_altitude(run, TARGET_D_M, 6.0)
        airborne = [p for p in run.pairs[n_climb:] if p.truth_z_m < -0.5]
        run.command(mavlink.MAV_CMD_DO_SET_MODE, *PX4_AUTO_LAND)
        end = time.monotonic() + 25.0
        while time.monotonic() < end:
            hb = run.recv("HEARTBEAT", 1.0)
            if hb is not None and not armed(hb):
                break
        landed = run.truth.latest()
        assert hb is not None and not armed(hb), "PX4 did not land and disarm"
    pid = firmware_pid("\n".join(log))
    assert pid is not None and not pid_alive(pid), "the sim left PX4 running"
    assert airborne, "no ATTITUDE paired with truth in the air"
    tilt = sorted(p.tilt_err_deg for p in airborne)
    yaw = sorted(p.yaw_err_deg for p in airborne)
    print(f"\nPX4 FIL: armed after {arm_s:.1f} s; hold truth z {min(held):.3f}..{max(held):.3f} m; "
          f"ATTITUDE vs truth over {len(tilt)} samples: tilt max {tilt[-1]:.2f} p50 {tilt[len(tilt) // 2]:.2f} deg, "
          f"yaw max {yaw[-1]:.2f} deg; landed at z {landed.position_ned_m[2]:.3f} m")
    assert tilt[-1] < 2.0
    assert all(abs(z - TARGET_D_M) < 0.5 for z in held[len(held) // 2:])
    assert landed.position_ned_m[2] > -0.05
