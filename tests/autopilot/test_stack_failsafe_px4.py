"""The failsafe chain on real PX4 SITL firmware, the stack as processes
(deploy/stacks/sitl-px4-truth.toml): in a hover at 1 m the MPC is killed (SIGKILL); the
bridge reports dead:mpc, streams the level hover with the brake, asks PX4 for AUTO.LAND until
it reports it, PX4 lands and disarms itself (figures printed: fault -> failsafe reported,
-> AUTO.LAND reported, -> on the ground and still, -> disarmed). The bridge killed: the
launcher restarts it within PX4's COM_OF_LOSS_T, the new bridge locks onto PX4 again and,
the MPC alive, flies its setpoints on (stream rule 2: applied after the arm it saw): PX4 stays
in OFFBOARD holding the hover inside the volume (measured: the fcu/status gap); else PX4's own
offboard-loss action must end it safe."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.autopilot.stack_harness import kill_in_flight, stack_run
from tests.autopilot.test_firmware_boots import free_px4_instance


@pytest.mark.parametrize("service", ["mpc", "bridge"])
def test_a_service_killed_in_flight_px4_lands_and_disarms(tmp_path: Path, px4_sitl_dir: Path, capsys,
                                                          service: str) -> None:
    with stack_run("sitl-px4-truth.toml", tmp_path, free_px4_instance(), px4_sitl_dir) as run:
        run.wait_ready()
        run.take_off()
        f = kill_in_flight(run, service, ("AUTO.LAND", "AUTO.LOITER"))
        st = list(run.obs.status)
        restart = next((i for i in range(1, len(st)) if st[i].seq < st[i - 1].seq), None)  # a new bridge counts from 0
        back = restart is not None
        gap = f"{(st[restart].stamp_ns - st[restart - 1].stamp_ns) * 1e-9:.2f} s" if restart else "never"
        with capsys.disabled():
            print(f"\nPX4, {service} SIGKILL at 1 m: {f}; fcu/status gap to a restarted bridge {gap}")
        if service == "bridge" and f.ground_s is None:   # the restarted bridge flies the MPC on
            s = run.obs.last_status()
            assert back and s is not None and s.offboard and s.armed and s.failsafe == "", s
            assert abs(run.obs.altitude_m() - 1.0) < 0.2 and f.max_ne_m < 0.5, f
            return
        if service == "mpc":   # the bridge's chain; a killed bridge: PX4's own offboard loss (COM_OF_LOSS_T)
            assert f.failsafe_s is not None and f.safe_mode_s is not None, (f, run.obs.last_status())
            assert f.disarmed_s is not None, f
        assert f.ground_s is not None, (f, run.obs.altitude_m())
        assert f.max_ne_m < 2.5, f
