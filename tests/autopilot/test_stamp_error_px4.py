"""The bridge's telemetry stamps against PX4's own clock over a 2-minute flight (issue 17
must-show: stamp error p99 <= 5 ms). Real PX4 SITL in px4-hil lockstep flies the
sitl-px4-truth stack: take-off, a hover on the MPC to 2 minutes from the take-off, land. The
bridge's late budget and stale-setpoint timeout are widened (0.25 s / 0.6 s) so that a loaded
machine's late MPC frames do not end the flight in the stale-setpoint failsafe: the stamps
are what is measured here, not the loop's timing (test_stack_px4.py counts late setpoints).

Stamp error = the bridge's fcu/imu stamp (its mapping of HIGHRES_IMU.time_usec onto the stack
clock, bridge/clock_offset.py) - the true stack instant of that time_usec (the sim's frame
log: when the HIL_SENSOR frame with that time_usec was handed to PX4; tests/autopilot/
stamp_truth.py). Counted from the arm to the land command; p50 / p99 / max of |error| and
the signed mean are printed.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from schemas.messages import ImuSample
from tests.autopilot.stack_harness import px4_bridge_edit, stack_run
from tests.autopilot.stamp_truth import frame_clock, imu_stamp_errors_s, tlog_imu_times
from tests.autopilot.test_firmware_boots import free_px4_instance

FLIGHT_S = 120.0
P99_MAX_S = 0.005
def recording_edit(tmp: Path, tlog: Path, frame_log: Path):
    """The stack-file edit: the sim writes its frame log, the bridge its .tlog, with the
    widened timing of the module doc (copies of the shipped configs, only those fields set)."""
    sim_cfg = tmp / "sim-frame-log.toml"
    sim_cfg.write_text(f'[px4_hil]\nframe_log_path = "{frame_log}"\n')
    return px4_bridge_edit(tmp, (('tlog_path = ""', f'tlog_path = "{tlog}"'),), sim_cfg)


def test_px4_telemetry_stamps_within_5_ms_of_px4s_clock_over_2_minutes(tmp_path: Path, px4_sitl_dir: Path,
                                                                          capsys) -> None:
    n = free_px4_instance()
    tlog, frame_log = tmp_path / "bridge.tlog", tmp_path / "frames.csv"
    imu: list[ImuSample] = []
    with stack_run("sitl-px4-truth.toml", tmp_path, n, px4_sitl_dir, recording_edit(tmp_path, tlog, frame_log)) as run:
        run.wait_ready()
        run.obs.bus.subscribe(ImuSample, imu.append)
        t_arm = time.monotonic_ns()
        run.take_off()
        time.sleep(max(0.0, FLIGHT_S - (time.monotonic_ns() - t_arm) * 1e-9))
        t_land, height_m = time.monotonic_ns(), run.obs.altitude_m()
        status = run.obs.last_status()
        run.land()
    samples = [s for s in imu if t_arm <= s.stamp_ns <= t_land]
    np.save(tmp_path / "imu_stamps.npy", np.array([(s.stamp_ns, *s.accel_mps2, *s.gyro_radps) for s in samples]))
    err = imu_stamp_errors_s(samples, tlog_imu_times(tlog, n + 1), frame_clock(frame_log))
    a = np.abs(err)
    p50, p99, mx = (float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())) if a.size else (0, 0, 0)
    with capsys.disabled():
        print(f"\nPX4 stamp error over {(t_land - t_arm) * 1e-9:.0f} s: {err.size}/{len(samples)} IMU samples matched, "
              f"|error| p50 {p50 * 1e3:.2f} ms, p99 {p99 * 1e3:.2f} ms, max {mx * 1e3:.2f} ms, mean "
              f"{float(err.mean()) * 1e3 if err.size else 0:+.2f} ms; height before land {height_m:.2f} m; "
              f"status before land {status}; load {os.getloadavg()}")
    assert (t_land - t_arm) * 1e-9 >= FLIGHT_S and height_m > 0.5, (height_m, status)
    assert err.size > 0.9 * len(samples) and err.size > 50 * FLIGHT_S, (err.size, len(samples))
    assert p99 <= P99_MAX_S, (p50, p99, mx)
