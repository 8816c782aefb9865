"""ArduPilot's EKF takes the stack's estimate (issue 11 point 5), on real ArduCopter firmware:
the bridge's [vision_out] sends the fused state (state/current) as ODOMETRY (MAV_FRAME_LOCAL_FRD,
body-frame velocity, covariances) at 50 Hz; ArduCopter boots with VISO_TYPE 1 (MAVLink) and
EK3_SRC1_POSXY / VELXY / POSZ / VELZ = 6 (external nav; GPS only gives the EKF origin), as
docs/real-vehicle.md tells a user to set them.

The stack: deploy/stacks/sitl-ardupilot.toml with the truth-injected estimator (the sim's truth
with the paper profile's delay and error: deploy/vo/injected-paper.toml) in place of the camera
and VO, the lightest source of our own the stack can fuse. A ground station of the test's own on
ArduCopter's SERIAL1 (TCP 5762 + 10 N) reads what ArduCopter's EKF says: its STATUSTEXT
"EKF3 IMU0 is using external nav data", EKF_STATUS_REPORT, and its LOCAL_POSITION_NED, which
must follow our estimate (and so the truth) through the take-off to 1 m and the hourglass."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from tests.autopilot.stack_harness import ROOT, stack_run
from tests.autopilot.test_firmware_boots import free_ardupilot_instance

mavlink = mavutil.mavlink
VISION_PARAMS = """# the stack's estimate as ArduCopter's position source (docs/real-vehicle.md)
VISO_TYPE       1
EK3_SRC1_POSXY  6
EK3_SRC1_VELXY  6
EK3_SRC1_POSZ   6
EK3_SRC1_VELZ   6
"""
CAMERA_SERVICE = '[[services]]\nname = "camera"\ncommand = "camera"\nconfig = "../camera/camera.toml"\n'
FOLLOW_RMS_M = 0.10     # ArduCopter's LOCAL_POSITION_NED against the truth at its arrival


class GroundStation:
    """pymavlink on SERIAL1: LOCAL_POSITION_NED, EKF_STATUS_REPORT and STATUSTEXT recorded
    on a thread, each with the monotonic time it came [s]."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=250, autoreconnect=True)
        self.lpn: list[tuple[float, Any]] = []
        self.ekf: list[tuple[float, Any]] = []
        self.texts: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _ask(self) -> None:
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT):
            self.conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e5, 0, 0, 0, 0, 0)

    def _run(self) -> None:
        last_ask = 0.0
        while not self._stop.is_set():
            if time.monotonic() - last_ask > 5.0:   # until it streams (the firmware may still boot)
                last_ask = time.monotonic()
                self._ask()
            m = self.conn.recv_match(type=["LOCAL_POSITION_NED", "EKF_STATUS_REPORT", "STATUSTEXT"], blocking=True,
                                     timeout=0.2)
            if m is None:
                continue
            t = time.monotonic()
            if m.get_type() == "LOCAL_POSITION_NED":
                self.lpn.append((t, m))
            elif m.get_type() == "EKF_STATUS_REPORT":
                self.ekf.append((t, m))
            else:
                self.texts.append(str(m.text))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()


def vision_stack(tmp: Path) -> Callable[[str], str]:
    """The edit of sitl-ardupilot.toml: injected estimator, no camera, vision_out on, the
    vision parameters loaded by the firmware."""
    parm = tmp / "vision.parm"
    parm.write_text(VISION_PARAMS)
    sim_cfg = tmp / "sim.toml"
    sim_cfg.write_text(f'[firmware]\nparams = ["{parm}"]\n')
    bridge = tmp / "bridge.toml"
    text = (ROOT / "deploy" / "autopilots" / "ardupilot" / "bridge.toml").read_text()
    head, sep, tail = text.partition("[vision_out]")
    bridge.write_text(head + sep + tail.replace("enabled = false", "enabled = true", 1))

    def edit(stack: str) -> str:
        stack = stack.replace('"--json-port", "9032"]', f'"--json-port", "9032", "--no-camera"]\nconfig = "{sim_cfg}"')
        stack = stack.replace('"../autopilots/ardupilot/bridge.toml"', f'"{bridge}"')
        stack = stack.replace('"../vo/vo-paper.toml"', '"../vo/injected-paper.toml"')
        return stack.replace(CAMERA_SERVICE, "")
    return edit


@pytest.mark.xfail(run=False, strict=True, reason=(
    "open (issue 11): passed once for its author (flags 0x37f, 8.1 cm rms); in the fresh-clone CI of 2026-12-22 "
    "(load ~1) the EKF took the estimate but its LOCAL_POSITION_NED was 1.2e6 m off the truth (an origin or "
    "frame mismatch, not found); `make test-autopilot` runs it"))
def test_arducopters_ekf_takes_the_stacks_estimate_and_follows_it(tmp_path: Path, ardupilot_sitl_bin: Path,
                                                                  capsys) -> None:
    n = free_ardupilot_instance()
    with stack_run("sitl-ardupilot.toml", tmp_path, n, ardupilot_sitl_bin, vision_stack(tmp_path)) as run:
        assert "camera" not in run.services and "injected" in run.stack_file.read_text()
        run.wait_ready()
        gcs = GroundStation(5762 + 10 * n)
        try:
            using = run.obs.wait_until(lambda: any("external nav" in t for t in gcs.texts), 120.0, period_s=0.5)
            t_air = time.monotonic()
            run.take_off()
            flight = run.hourglass()
            lpn = list(gcs.lpn)
            truth = list(run.obs.truth)
        finally:
            gcs.close()
        ekf = gcs.ekf[-1][1] if gcs.ekf else None
    t_truth = np.array([g.stamp_ns for g in truth]) * 1e-9
    p_truth = np.array([g.position_ned_m for g in truth])
    airborne = [(t, m) for t, m in lpn if t >= t_air + 3.0]   # from the climb's end through the hourglass
    at = [max(0, int(np.searchsorted(t_truth, t)) - 1) for t, _ in airborne]   # the truth at each arrival
    err = np.array([np.array([m.x, m.y, m.z]) - p_truth[i] for i, (_, m) in zip(at, airborne, strict=True)])
    rms = float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))) if len(err) else float("nan")
    with capsys.disabled():
        print(f"\nArduCopter EKF on our ODOMETRY: texts {[t for t in gcs.texts if 'EKF' in t or 'nav' in t][-6:]}; "
              f"EKF_STATUS_REPORT flags {ekf and hex(ekf.flags)} (pos_horiz_var {ekf and ekf.pos_horiz_variance:.3f}); "
              f"its LOCAL_POSITION_NED against truth {rms * 100:.1f} cm rms over {len(err)} samples; "
              f"the stack's hourglass {flight.rms_m * 100:.2f} cm rms")
    assert using, gcs.texts[-20:]
    assert ekf is not None and ekf.flags & mavlink.EKF_POS_HORIZ_ABS and ekf.flags & mavlink.EKF_VELOCITY_HORIZ, ekf
    assert len(err) > 50 and rms < FOLLOW_RMS_M, (len(err), rms)
