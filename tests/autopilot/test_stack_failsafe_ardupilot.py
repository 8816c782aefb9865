"""The failsafe chain on real ArduCopter firmware, the stack as processes
(deploy/stacks/sitl-ardupilot-fcu.toml: ArduCopter's EKF as the source, no camera, the lightest
stack that flies the MPC through the bridge): in a hover at 1 m a service is killed (SIGKILL).
The MPC: the bridge reports dead:mpc, streams the level hover with the brake, asks ArduCopter
for LAND until it reports it. The bridge: the launcher restarts it; the restarted bridge finds
an armed vehicle it did not fly (stream rule: idle only) while ArduCopter's GUID_TIMEOUT holds
level at climb rate 0. Each must end on the ground inside the volume (figures printed:
fault -> failsafe reported, -> LAND reported, -> on the ground and still, -> disarmed)."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.autopilot.stack_harness import kill_in_flight, stack_run
from tests.autopilot.test_firmware_boots import free_ardupilot_instance


@pytest.mark.parametrize("service", ["mpc", pytest.param("bridge", marks=pytest.mark.xfail(
    run=False, strict=True, reason="open (issue 11): the flight failsafes before the bridge is killed; "
    "run by make test-autopilot (--runxfail)"))])
def test_a_service_killed_in_flight_arducopter_ends_on_the_ground(tmp_path: Path, ardupilot_sitl_bin: Path, capsys,
                                                                  service: str) -> None:
    with stack_run("sitl-ardupilot-fcu.toml", tmp_path, free_ardupilot_instance(), ardupilot_sitl_bin) as run:
        run.wait_ready()
        assert run.obs.wait_until(lambda: len(run.vo) > 50, 90.0), (len(run.vo), run.log_tail())
        run.take_off()
        f = kill_in_flight(run, service, ("LAND", "ALT_HOLD", "LOITER"))
        with capsys.disabled():
            print(f"\nArduCopter, {service} SIGKILL at 1 m: {f}")
        if service == "mpc":   # the bridge's chain; a killed bridge: its restart's or ArduCopter's own
            assert f.failsafe_s is not None and f.safe_mode_s is not None, (f, run.obs.last_status())
        assert f.ground_s is not None, (f, run.obs.altitude_m())
        assert f.max_ne_m < 2.5, f
