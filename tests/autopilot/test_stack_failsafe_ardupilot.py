"""The failsafe chain on real ArduCopter firmware, the stack as processes
(deploy/stacks/sitl-ardupilot-fcu.toml: ArduCopter's EKF as the source, no camera, the lightest
stack that flies the MPC through the bridge): in a hover at 1 m the MPC is killed (SIGKILL);
the bridge reports dead:mpc, streams the level hover with the brake, asks ArduCopter for LAND
until it reports it, and the vehicle ends on the ground, disarmed by ArduCopter, inside the
volume. The bridge killed: the launcher restarts it; the restarted bridge finds an armed
vehicle it did not fly (stream rule: idle only) and ArduCopter's GUID_TIMEOUT holds level at
climb rate 0 meanwhile; it must end on the ground (figures printed: fault -> failsafe
reported, -> LAND reported, -> on the ground and still, -> disarmed)."""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from tests.autopilot.stack_harness import stack_run
from tests.autopilot.test_firmware_boots import free_ardupilot_instance

GROUND_M, STILL_MPS, NE_MAX_M = 0.08, 0.15, 2.5


def first_after(obs, t0: float, what, timeout_s: float) -> float | None:
    """Seconds from t0 until ``what()`` holds (polled at 20 Hz), None if never within timeout_s."""
    while time.monotonic() - t0 < timeout_s:
        if what():
            return time.monotonic() - t0
        time.sleep(0.05)
    return None


@pytest.mark.parametrize("service", ["mpc", "bridge"])
def test_a_service_killed_in_flight_arducopter_ends_on_the_ground(tmp_path: Path, ardupilot_sitl_bin: Path, capsys,
                                                                  service: str) -> None:
    with stack_run("sitl-ardupilot-fcu.toml", tmp_path, free_ardupilot_instance(), ardupilot_sitl_bin) as run:
        run.wait_ready()
        assert run.obs.wait_until(lambda: len(run.vo) > 50, 90.0), (len(run.vo), run.log_tail())
        run.take_off()
        time.sleep(2.0)
        s = run.obs.last_status()
        assert s is not None and s.failsafe == "" and s.armed, ("a failsafe before the fault (load?)", s)
        t0 = time.monotonic()
        os.kill(run.health[service].pid, signal.SIGKILL)
        failsafe_s = first_after(run.obs, t0, lambda: run.obs.failsafe() != "", 10.0)
        land_s = first_after(run.obs, t0, lambda: run.obs.mode() == "LAND", 15.0)

        def on_ground() -> bool:
            g = run.obs.truth[-1]
            return -g.position_ned_m[2] < GROUND_M and float(np.linalg.norm(g.velocity_ned_mps)) < STILL_MPS
        ground_s = first_after(run.obs, t0, on_ground, 30.0)
        disarmed_s = first_after(run.obs, t0, lambda: not run.obs.last_status().armed, 40.0)
        n0 = next(i for i, g in enumerate(run.obs.truth) if g.stamp_ns >= s.stamp_ns)
        ne = max(max(abs(g.position_ned_m[0]), abs(g.position_ned_m[1])) for g in run.obs.truth[n0:])
        with capsys.disabled():
            print(f"\nArduCopter, {service} SIGKILL at 1 m: failsafe {run.obs.failsafe()!r} +{failsafe_s} s, "
                  f"LAND reported +{land_s} s, "
                  f"on the ground +{ground_s} s, disarmed +{disarmed_s} s, max |N|,|E| {ne:.2f} m")
        if service == "mpc":   # the bridge's chain; a killed bridge: its restart's or ArduCopter's own
            assert failsafe_s is not None, run.obs.last_status()
            assert land_s is not None, run.obs.last_status()
        assert ground_s is not None, run.obs.altitude_m()
        assert ne < NE_MAX_M
