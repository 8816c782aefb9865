"""One command flies real ArduCopter firmware (`contractflight up --stack
deploy/stacks/sitl-ardupilot.toml`): the sim serves ArduCopter's JSON physics with our hexrotor
and downward camera, camera -> VO -> fusion -> MPC -> bridge -> ArduCopter GUIDED_NOGPS (thrust
semantics, GUID_OPTIONS set by the bridge) -> motors -> our physics. Take-off, the hourglass
within 5 cm rms of the reference (truth against r(t)), land, ArduCopter disarms itself."""
from __future__ import annotations

from pathlib import Path

from tests.autopilot.stack_harness import stack_run
from tests.autopilot.test_firmware_boots import free_ardupilot_instance

RMS_MAX_M = 0.05


def fly_the_hourglass(stack: str, tmp_path: Path, firmware: Path, capsys) -> None:
    with stack_run(stack, tmp_path, free_ardupilot_instance(), firmware) as run:
        run.wait_ready()
        t0_ns = run.obs.truth[-1].stamp_ns
        arm_s = run.take_off()
        flight = run.hourglass()
        land_s = run.land()
        with capsys.disabled():
            print(f"\n{stack}: arm+climb {arm_s:.1f} s, hourglass rms {flight.rms_m * 100:.2f} cm, "
                  f"max {flight.max_m * 100:.1f} cm ({flight.samples} truth samples), late setpoints "
                  f"{flight.late_setpoints}/{flight.setpoints}, land+disarm {land_s:.1f} s")
            if flight.rms_m > RMS_MAX_M:
                print(run.trace(t0_ns))
        assert flight.samples > 100, flight
        assert flight.rms_m <= RMS_MAX_M, flight


def test_arducopter_flies_the_hourglass_from_camera_frames(tmp_path: Path, ardupilot_sitl_bin: Path, capsys) -> None:
    fly_the_hourglass("sitl-ardupilot.toml", tmp_path, ardupilot_sitl_bin, capsys)
