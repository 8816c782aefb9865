"""The bridge against real PX4 SITL firmware (marked `autopilot`; skipped with the build command
when PX4 is not built): `contractflight sim --backend px4-hil` runs PX4 on our physics and the
bridge, as it runs in a process, takes PX4's offboard link. PX4 sends STATUSTEXT only on links
where it has seen a ground station: with the bridge's ground-station HEARTBEAT its texts (the
logger's, an arming refusal's, chunks joined) reach fcu/status; without it, none does (issue 17
point 4). Discovery reads MPC_THR_HOVER and the clock offset follows PX4's TIMESYNC."""
from __future__ import annotations

import time

import msgspec
import pytest

from tests.autopilot.conftest import find_px4_sitl, found_or_skip
from tests.autopilot.test_firmware_boots import free_px4_instance
from tests.bridge.harness import bridge_config, running_bridge, wait_until
from tests.procs import running

pytestmark = pytest.mark.autopilot
HOVER = 0.49          # our hexa's MPC_THR_HOVER (services/sim/px4_airframe.py)


def _texts(h) -> set[str]:
    return {s.message for s in h.status} - {""}


@pytest.mark.parametrize("gcs_heartbeat", [True, False])
def test_px4_texts_reach_fcu_status_through_the_ground_station_heartbeat(gcs_heartbeat):
    px4 = found_or_skip(find_px4_sitl())
    n = free_px4_instance()
    cfg = bridge_config(f"udpin:127.0.0.1:{14540 + n}")
    cfg = msgspec.structs.replace(cfg, link=msgspec.structs.replace(cfg.link, px4_gcs_heartbeat=gcs_heartbeat))
    with running("sim", "--no-bus", "--no-camera", "--backend", "px4-hil", "--firmware", str(px4),
                 "--firmware-instance", str(n), "--hil-port", str(4560 + n)) as proc, running_bridge(cfg) as h:
        assert wait_until(lambda: h.node.fcu.personality == "px4", 90), "PX4 was never discovered"
        assert wait_until(lambda: h.node.fcu.mapper.cfg.hover_thrust == pytest.approx(HOVER, abs=2e-3), 30)
        assert wait_until(lambda: h.node.fcu.decoder.offset.source == "timesync", 30)
        h.command("arm", timeout_s=10)          # refused or not, PX4 says something about it
        h.command("disarm", timeout_s=10)
        if gcs_heartbeat:
            assert wait_until(lambda: _texts(h), 30), "no PX4 text on fcu/status"
        else:
            time.sleep(5.0)                      # the same chance to speak, for the contrast
            assert _texts(h) == set()
        assert proc.poll() is None
    print(f"\nPX4 texts on fcu/status (ground-station heartbeat {gcs_heartbeat}): {sorted(_texts(h))}")


def _imu_rate_hz(imu: list) -> float:
    """IMU samples per second of PX4's own clock (their stamps), over the list."""
    span_s = (imu[-1].stamp_ns - imu[0].stamp_ns) / 1e9
    return (len(imu) - 1) / span_s if span_s > 0 else 0.0


def test_a_px4_restart_is_rediscovered_and_the_rates_asked_for_again():
    """issue 17 point 5: after a restart PX4 streams at its defaults (IMU 50 Hz) until asked
    again. The sim restarts PX4 (`cmd sim firmware_reboot`); its clock starts again from 0."""
    from schemas.messages import Command, ImuSample

    px4 = found_or_skip(find_px4_sitl())
    n = free_px4_instance()
    with running_bridge(bridge_config(f"udpin:127.0.0.1:{14540 + n}")) as h, \
            running("sim", "--connect", h.endpoint, "--vehicle", h.vehicle, "--no-camera", "--backend", "px4-hil",
                    "--firmware", str(px4), "--firmware-instance", str(n), "--hil-port", str(4560 + n)) as proc:
        imu: list = []
        h.bus.subscribe(ImuSample, imu.append)
        assert wait_until(lambda: h.node.fcu.personality == "px4", 90), "PX4 was never discovered"
        assert wait_until(lambda: len(imu) > 400, 30)
        imu.clear()
        assert wait_until(lambda: len(imu) > 200, 30)
        before = _imu_rate_hz(imu)
        h.bus.publisher("cmd/{service}", "sim").put(Command(target="sim", verb="firmware_reboot"))
        assert wait_until(lambda: h.node.fcu.rediscoveries >= 1, 60), "no rediscovery after the restart"
        assert wait_until(lambda: h.node.fcu.mapper.cfg.hover_thrust == pytest.approx(HOVER, abs=2e-3), 30)
        time.sleep(2.0)                            # the rate requests answered
        imu.clear()
        assert wait_until(lambda: len(imu) > 200, 30)
        after = _imu_rate_hz(imu)
        assert proc.poll() is None
    print(f"\nPX4 HIGHRES_IMU before the restart {before:.0f} Hz, after {after:.0f} Hz (PX4's default 50); "
          f"rediscoveries {h.node.fcu.rediscoveries}")
    assert before > 100 and after > 100
