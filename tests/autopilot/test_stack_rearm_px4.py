"""A re-arm after a failsafe landing on real PX4 SITL does not fly away (issue 17 item 1: PX4
reports OFFBOARD again after it disarms, and the bridge used to accept `arm` with dead:mpc
latched and stream a level hover: +1.6 m and 2.1 m of drift in 10 s). The stack as processes
(sitl-px4-truth.toml): in a hover the MPC is killed, the failsafe lands, PX4 disarms; `arm`
is then refused while dead:mpc is latched, and so is `reset_failsafe` while the MPC is dead;
the operator forces it (`reset_failsafe force`) and arms with no setpoint producer alive
(issue 17 item 2): for 10 s the vehicle stays on the ground (below 0.3 m, within 0.3 m of
where it landed). The bridge's timing is load-tolerant
(stack_harness.LOAD_TOLERANT): the subject is the re-arm, not the loop's timing."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from services.runtime.cmd_cmd import send_command
from tests.autopilot.stack_harness import kill_in_flight, px4_bridge_edit, stack_run
from tests.autopilot.test_firmware_boots import free_px4_instance

WATCH_S, HEIGHT_MAX_M, DRIFT_MAX_M = 10.0, 0.3, 0.3


def test_a_rearm_after_a_failsafe_landing_px4_does_not_fly_away(tmp_path: Path, px4_sitl_dir: Path,
                                                                capsys) -> None:
    edit = px4_bridge_edit(tmp_path)
    with stack_run("sitl-px4-truth.toml", tmp_path, free_px4_instance(), px4_sitl_dir, edit) as run:
        run.wait_ready()
        run.take_off()
        f = kill_in_flight(run, "mpc", ("AUTO.LAND", "AUTO.LOITER"))
        assert f.disarmed_s is not None, f
        latched = run.command("arm")
        reset = run.command("reset_failsafe")
        forced = send_command(run.obs.bus, "bridge", "reset_failsafe", argument="force", timeout_s=20.0)
        rearm = run.command("arm")
        landed = np.array(run.obs.truth[-1].position_ned_m)
        n0 = len(run.obs.truth)
        time.sleep(WATCH_S)
        p = np.array([g.position_ned_m for g in run.obs.truth_since(n0)])
        status = run.obs.last_status()
        height, drift = float(-p[:, 2].min()), float(np.max(np.linalg.norm(p[:, :2] - landed[:2], axis=1)))
        with capsys.disabled():
            print(f"\nPX4 re-arm after the failsafe landing ({f}): arm with dead:mpc latched -> {latched}; "
                  f"reset_failsafe -> {reset}; reset_failsafe force -> {forced}; arm -> {rearm}; "
                  f"over {WATCH_S:.0f} s: max height {height:.2f} m, "
                  f"drift {drift:.2f} m; {status}; load {os.getloadavg()}")
        assert latched is not None and not latched.ok, latched
        assert reset is not None and not reset.ok, reset
        assert height < HEIGHT_MAX_M and drift < DRIFT_MAX_M, (height, drift)
