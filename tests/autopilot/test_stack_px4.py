"""Real PX4 SITL firmware flies the stack (`contractflight up --stack
deploy/stacks/sitl-px4-truth.toml`): the sim serves PX4's simulator MAVLink API (px4-hil) with
our physics, the truth-injected contract estimator stands in for motion capture, fusion -> MPC
-> bridge -> PX4 OFFBOARD (attitude + thrust) -> motors -> our physics. Take-off, the hourglass
within 5 cm rms of the reference, land, PX4 disarms itself; PX4's own texts (STATUSTEXT, sent
to ground-station links: the bridge heartbeats as one too) reach fcu/status; the late
setpoints of the flight are counted and printed."""
from __future__ import annotations

from pathlib import Path

from tests.autopilot.stack_harness import stack_run
from tests.autopilot.test_firmware_boots import free_px4_instance

RMS_MAX_M = 0.05
#: fcu/status messages the bridge writes itself (the rest are the autopilot's STATUSTEXTs)
BRIDGE_PREFIXES = ("failsafe", "mode ", "arm", "disarm", "pre-flight", "land", "offboard", "hold", "takeoff",
                   "start", "reset")


def test_px4_flies_the_hourglass_on_a_motion_capture_like_source(tmp_path: Path, px4_sitl_dir: Path,
                                                                 capsys) -> None:
    with stack_run("sitl-px4-truth.toml", tmp_path, free_px4_instance(), px4_sitl_dir) as run:
        run.wait_ready()
        t0_ns = run.obs.truth[-1].stamp_ns if run.obs.truth else 0
        arm_s = run.take_off()
        flight = run.hourglass()
        land_s = run.land()
        texts = sorted({s.message for s in run.obs.status if s.message})
        px4_texts = [t for t in texts if not t.lower().startswith(BRIDGE_PREFIXES)]
        with capsys.disabled():
            print(f"\nPX4: arm+climb {arm_s:.1f} s, hourglass rms {flight.rms_m * 100:.2f} cm, max "
                  f"{flight.max_m * 100:.1f} cm, best fit {flight.rms_at_lag_m * 100:.2f} cm at "
                  f"{flight.lag_s * 1000:.0f} ms; late setpoints {flight.late_setpoints}/{flight.setpoints} "
                  f"({100.0 * flight.late_setpoints / max(flight.setpoints, 1):.1f} %), land+disarm {land_s:.1f} s; "
                  f"fcu/status texts {texts}")
            if flight.rms_m > RMS_MAX_M:
                print(run.trace(t0_ns))
        assert px4_texts, texts
        assert flight.samples > 100, flight
        assert flight.rms_m <= RMS_MAX_M, flight
