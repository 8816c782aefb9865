"""PX4's EKF2 fuses the stack's estimate (issue 17 item 3, bridge/vision_out.py): the
sitl-px4-truth stack flies real PX4 SITL (px4-hil) with the bridge's [vision_out] on (ODOMETRY
LOCAL_NED from state/current) and PX4 booted with deploy/autopilots/px4/vision.params
(EKF2_EV_CTRL 7, EKF2_HGT_REF 3, GNSS off: EKF2_GPS_CTRL 0). With no GNSS, vision is PX4's
only horizontal position source, so ESTIMATOR_STATUS reporting a relative horizontal position
and LOCAL_POSITION_NED following the truth from the take-off to the landing (through the
hourglass when a loaded machine lets the MPC fly it) show EKF2 fusing it.

PX4's messages come from the bridge's .tlog; LOCAL_POSITION_NED.time_boot_ms is put on the
stack clock by the sim's frame log (the true instant, tests/autopilot/stamp_truth.py) and
compared with sim/truth there."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from tests.autopilot.stack_harness import ROOT, px4_bridge_edit, stack_run
from tests.autopilot.stamp_truth import frame_clock
from tests.autopilot.test_firmware_boots import free_px4_instance

VISION_PARAMS = ROOT / "deploy" / "autopilots" / "px4" / "vision.params"
ESTIMATOR_POS_HORIZ_REL = mavutil.mavlink.ESTIMATOR_POS_HORIZ_REL
RMS_MAX_M = 0.05
CEILING_M = 3.0       # the flight stays below this [m]: a feedback of a bad estimate through EKF2 is a fly-away
VISION_OFF, VISION_ON = ('enabled = false\ntopic = "state/current"', 'enabled = true\ntopic = "state/current"')


def vision_edit(tmp: Path, tlog: Path, frame_log: Path):
    """The stack-file edit: PX4 booted with vision.params (and the frame log); the bridge
    sends its estimate ([vision_out] enabled) and writes a .tlog, its timing load-tolerant
    (stack_harness.LOAD_TOLERANT: the figure is EKF2's, not the loop's timing)."""
    sim_cfg = tmp / "sim-vision.toml"
    sim_cfg.write_text(f'[firmware]\nparams = ["{VISION_PARAMS}"]\n\n[px4_hil]\nframe_log_path = "{frame_log}"\n')
    return px4_bridge_edit(tmp, (('tlog_path = ""', f'tlog_path = "{tlog}"'), (VISION_OFF, VISION_ON)), sim_cfg)


def px4_estimate(tlog: Path, system_id: int) -> tuple[np.ndarray, list[int]]:
    """PX4's LOCAL_POSITION_NED rows (time_boot_ms, x, y, z) and ESTIMATOR_STATUS flags."""
    log = mavutil.mavlink_connection(str(tlog))
    pos, flags = [], []
    while (m := log.recv_match(type=["LOCAL_POSITION_NED", "ESTIMATOR_STATUS"])) is not None:
        if m.get_srcSystem() != system_id:
            continue
        if m.get_type() == "LOCAL_POSITION_NED":
            pos.append((m.time_boot_ms, m.x, m.y, m.z))
        else:
            flags.append(int(m.flags))
    return np.array(pos, dtype=float), flags


def test_px4_ekf2_fuses_the_stacks_odometry(tmp_path: Path, px4_sitl_dir: Path, capsys) -> None:
    n = free_px4_instance()
    tlog, frame_log = tmp_path / "bridge.tlog", tmp_path / "frames.csv"
    with stack_run("sitl-px4-truth.toml", tmp_path, n, px4_sitl_dir, vision_edit(tmp_path, tlog, frame_log)) as run:
        run.wait_ready()
        n_truth = len(run.obs.truth)
        run.take_off()
        hourglass = ""
        try:
            hourglass = f"hourglass rms {run.hourglass().rms_m * 100:.2f} cm"
        except AssertionError as e:      # a loaded machine's stale-setpoint failsafe: PX4 lands it
            hourglass = f"hourglass not flown ({str(e)[:120]})"
        run.obs.wait_until(lambda: (s := run.obs.last_status()) is not None and not s.armed, 40.0)
        truth = run.obs.truth_since(n_truth)
    pos, flags = px4_estimate(tlog, n + 1)
    t_us, sent_ns = frame_clock(frame_log)
    stamps = np.interp(pos[:, 0] * 1000.0, t_us, sent_ns)          # PX4 time -> the true stack instant
    ts = np.array([g.stamp_ns for g in truth], dtype=float)
    inside = (stamps >= ts[0]) & (stamps <= ts[-1])
    true_p = np.column_stack([np.interp(stamps[inside], ts, [g.position_ned_m[i] for g in truth]) for i in range(3)])
    d = pos[inside, 1:] - true_p
    rms_xy, rms_z = float(np.sqrt(np.mean(np.sum(d[:, :2] ** 2, 1)))), float(np.sqrt(np.mean(d[:, 2] ** 2)))
    rel = sum(bool(f & ESTIMATOR_POS_HORIZ_REL) for f in flags[-30:])
    climb = float(-true_p[:, 2].min()) if len(true_p) else 0.0
    with capsys.disabled():
        print(f"\nPX4 EKF2 on the stack's ODOMETRY (GNSS off): LOCAL_POSITION_NED vs truth over the hourglass "
              f"{int(inside.sum())} samples, rms horizontal {rms_xy * 100:.2f} cm, vertical {rms_z * 100:.2f} cm; "
              f"ESTIMATOR_STATUS pos_horiz_rel in {rel} of the last {len(flags[-30:])}; {hourglass}; "
              f"climb {climb:.2f} m; load {os.getloadavg()}")
    assert inside.sum() > 100 and climb > 0.8, (inside.sum(), climb)
    assert climb < CEILING_M, f"fly-away: {climb:.1f} m (PX4 fused a bad estimate as its height reference)"
    assert rel > 0, flags[-30:]
    assert rms_xy <= RMS_MAX_M and rms_z <= RMS_MAX_M, (rms_xy, rms_z)
