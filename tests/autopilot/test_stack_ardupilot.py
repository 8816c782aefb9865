"""One command flies real ArduCopter firmware (`contractflight up --stack
deploy/stacks/sitl-ardupilot.toml`): the sim serves ArduCopter's JSON physics with our hexrotor
and downward camera, camera -> VO -> fusion -> MPC -> bridge -> ArduCopter GUIDED_NOGPS (thrust
semantics, GUID_OPTIONS set by the bridge) -> motors -> our physics. Take-off, the hourglass
within 5 cm rms of the reference (truth against r(t)), land, ArduCopter disarms itself.
The same with deploy/stacks/sitl-ardupilot-fcu.toml: no camera, ArduCopter's own EKF
(LOCAL_POSITION_NED through the bridge's fcu_estimate) is the position source."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.autopilot.stack_harness import stack_run
from tests.autopilot.test_firmware_boots import free_ardupilot_instance

RMS_MAX_M = 0.05
#: known open (issue 11): not run by `make test`, run by `make test-autopilot` (--runxfail)
KNOWN_OPEN = pytest.mark.xfail(run=False, strict=True, reason=(
    "open: on real ArduCopter the hourglass is flown end to end without a failsafe (the VO on the MPC's profile, "
    "ArduCopter's attitude response tuned in deploy/sitl/fil-ardupilot.parm) at 7.5 cm rms from the camera, of it a "
    "6 cm steady North offset (ArduCopter's uncalibrated accelerometer: our IMU's 0.02 m/s^2 bias, no integral "
    "action in the MPC); on its own EKF the estimate is 4 cm off the truth when healthy and went 80 cm off in the "
    "last run. 2026-12-25 (after the VO's contract monitor went on by default, and with the bridge's attitude trim "
    "learned in steady flight): 13.2 / 27.2 cm from the camera, 2.3-2.7 m on its own EKF; in every run the vehicle "
    "lost its height in the hourglass's fast East sweep (1 m -> the ground within ~1.5 s, GUIDED_NOGPS kept, the "
    "learned hover thrust rising 5-10 %: ArduCopter did not give the thrust asked; with the trim off too), and one "
    "camera take-off ended in stale_setpoint (ArduCopter's rate loop could not follow: MOTB ThrOut 0.46 at ThO 1.0); "
    "with ATC_RAT_RLL/PIT_P = _I = 0.35 (fil-ardupilot.parm) 6.83 / 7.44 / 6.51 cm from the camera and 6.92 cm "
    "on its own EKF (was 2.3-2.7 m), no height loss; "
    "see docs/real-vehicle.md"))


def fly_the_hourglass(stack: str, tmp_path: Path, firmware: Path, capsys, estimate_timeout_s: float = 0.0) -> None:
    with stack_run(stack, tmp_path, free_ardupilot_instance(), firmware) as run:
        run.wait_ready()
        if estimate_timeout_s:   # the autopilot's EKF: LOCAL_POSITION_NED once its GPS checks pass
            assert run.obs.wait_until(lambda: len(run.vo) > 50, estimate_timeout_s), (len(run.vo), run.log_tail())
        t0_ns = run.obs.truth[-1].stamp_ns
        arm_s = run.take_off()
        flight = run.hourglass()
        land_s = run.land()
        with capsys.disabled():
            print(f"\n{stack}: arm+climb {arm_s:.1f} s, hourglass rms {flight.rms_m * 100:.2f} cm, "
                  f"max {flight.max_m * 100:.1f} cm, best fit {flight.rms_at_lag_m * 100:.2f} cm at a lag of "
                  f"{flight.lag_s * 1000:.0f} ms ({flight.samples} truth samples), late setpoints "
                  f"{flight.late_setpoints}/{flight.setpoints}, land+disarm {land_s:.1f} s")
            if flight.rms_m > RMS_MAX_M:
                print(run.trace(t0_ns))
        assert flight.samples > 100, flight
        assert flight.rms_m <= RMS_MAX_M, flight


@KNOWN_OPEN
def test_arducopter_flies_the_hourglass_from_camera_frames(tmp_path: Path, ardupilot_sitl_bin: Path, capsys) -> None:
    fly_the_hourglass("sitl-ardupilot.toml", tmp_path, ardupilot_sitl_bin, capsys)


@KNOWN_OPEN
def test_arducopter_flies_the_hourglass_on_its_own_ekf_without_a_camera(tmp_path: Path, ardupilot_sitl_bin: Path,
                                                                        capsys) -> None:
    fly_the_hourglass("sitl-ardupilot-fcu.toml", tmp_path, ardupilot_sitl_bin, capsys, estimate_timeout_s=90.0)
