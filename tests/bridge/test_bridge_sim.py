"""The bridge node against the sim's MAVLink autopilot endpoint (services/sim) over real
sockets: PX4 personality on UDP (as PX4 SITL's offboard link), ArduPilot on TCP (as
ArduPilot SITL's 5760): discovery, offboard entry, LET setpoints into the autopilot,
telemetry with stack-clock stamps, the failsafe's safe-mode request, signing."""
from __future__ import annotations

import math
import time

import msgspec
import pytest

from bridge.config import LinkConfig
from schemas.messages import AttitudeSample, AttitudeSetpoint, ImuSample, RangeSample
from tests.bridge.harness import bridge_config, running_bridge, running_sim, wait_until

MS = 1_000_000
KEY = "c0ffee" * 10 + "abcd"                     # 64 hex chars


def _setpoint(roll: float, apply_at_ns: int, thrust_accel: float = 0.0) -> AttitudeSetpoint:
    return AttitudeSetpoint(roll_rad=roll, pitch_rad=0.0, thrust_accel_mps2=thrust_accel, apply_at_ns=apply_at_ns)


def test_px4_sim_discovery_offboard_entry_after_prestream_and_let_setpoints():
    with running_sim("px4") as (sim, ep, url), running_bridge(bridge_config(url, stale_after_s=2.0)) as h:
        assert wait_until(lambda: h.node.personality == "px4", 5)
        assert wait_until(lambda: h.node.mapper.cfg.hover_thrust == pytest.approx(sim.autopilot.hover_thrust), 3)
        t0 = time.monotonic()
        r = h.command("offboard", timeout_s=6)
        assert r is not None and r.ok, r
        assert time.monotonic() - t0 >= h.node.config.offboard_prestream_s - 0.05   # streamed first
        assert sim.autopilot.mode.name == "OFFBOARD"
        assert h.command("arm").ok and sim.autopilot.armed
        pub = h.bus.publisher(AttitudeSetpoint)
        n0 = sim.autopilot.accepted_setpoints
        at = time.monotonic_ns() + 40 * MS
        pub.put(_setpoint(0.1, at, thrust_accel=0.3))
        assert wait_until(lambda: sim.autopilot._active is not None and sim.autopilot._active.q_wxyz[1]
                          == pytest.approx(math.sin(0.05), abs=1e-5), 2)
        assert sim.autopilot._active.thrust == pytest.approx(h.node.mapper.map(0.1, 0.0, 0.3).thrust, rel=1e-5)
        assert sim.autopilot.accepted_setpoints > n0
        assert wait_until(lambda: h.last_status().offboard and h.last_status().armed, 2)
        assert h.last_status().mode == "OFFBOARD"


def test_ardupilot_sim_over_tcp_telemetry_on_fcu_topics_with_sane_stamps():
    imu, att, rng = [], [], []
    with running_sim("ardupilot") as (sim, ep, url), running_bridge(bridge_config(url)) as h:
        h.bus.subscribe(ImuSample, lambda m: imu.append((time.monotonic_ns(), m)))
        h.bus.subscribe(AttitudeSample, lambda m: att.append((time.monotonic_ns(), m)))
        h.bus.subscribe(RangeSample, lambda m: rng.append((time.monotonic_ns(), m)))
        assert wait_until(lambda: h.node.personality == "ardupilot", 5)
        assert wait_until(lambda: h.last_status().autopilot == "ardupilot" and h.last_status().mode == "STABILIZE", 3)
        time.sleep(1.5)
        assert h.node.mapper.semantics == "climb_rate"
        r = h.command("offboard")
        assert r.ok and sim.autopilot.mode.name == "GUIDED_NOGPS"
    assert len(imu) > 150 and len(att) > 75 and len(rng) > 15          # 200 / 100 / 20 Hz asked
    for series in (imu, att, rng):
        lags = [(got - m.stamp_ns) / 1e6 for got, m in series[len(series) // 2:]]
        assert min(lags) > -0.1, lags[:10]                                # never in the future
        assert sorted(lags)[len(lags) // 2] < 60, lags[:10]               # recent (the range is 20 Hz)
        stamps = [m.stamp_ns for _, m in series]
        assert stamps == sorted(stamps)
    assert imu[-1][1].accel_mps2[2] == pytest.approx(-9.8, abs=0.5)      # at rest: -g on body z
    d = rng[-1][1].distance_m                                           # on the ground: below min -> NaN
    assert (math.isnan(d) or d < 0.5) and rng[-1][1].max_m > 1.0
    assert att[-1][1].q_wxyz[0] == pytest.approx(1.0, abs=0.01)


def test_stale_setpoints_make_the_px4_sim_land_via_the_bridges_request():
    cfg = bridge_config("", stale_after_s=0.25, safe_mode_after_s=0.3)
    with running_sim("px4") as (sim, ep, url):
        cfg = msgspec.structs.replace(cfg, link=LinkConfig(url=url))
        with running_bridge(cfg) as h:
            assert wait_until(lambda: h.node.personality == "px4", 5)
            assert h.command("offboard", timeout_s=6).ok and sim.autopilot.mode.name == "OFFBOARD"
            assert h.command("arm").ok
            pub = h.bus.publisher(AttitudeSetpoint)
            for _ in range(10):
                pub.put(_setpoint(0.0, time.monotonic_ns() + 20 * MS))
                time.sleep(0.02)
            assert wait_until(lambda: h.last_status().failsafe == "stale_setpoint", 1)
            assert sim.autopilot.mode.name == "OFFBOARD"                # level hover streamed first
            assert wait_until(lambda: sim.autopilot.mode.name == "AUTO.LAND", 3)
            assert wait_until(lambda: "AUTO.LAND" in h.last_status().message, 2)
            assert sim.autopilot.failsafe == ""                          # the autopilot's own did not fire


def test_signed_sim_accepts_the_bridges_signed_setpoints_and_ignores_an_unsigned_bridge(tmp_path):
    key_file = tmp_path / "mavlink.key"
    key_file.write_text(KEY + "\n")
    with running_sim("px4", signing_key=KEY) as (sim, ep, url):
        cfg = msgspec.structs.replace(bridge_config(url), link=LinkConfig(url=url, signing_key_file=str(key_file)))
        with running_bridge(cfg) as h:
            assert wait_until(lambda: h.node.personality == "px4", 5)
            h.bus.publisher(AttitudeSetpoint).put(_setpoint(0.05, time.monotonic_ns()))
            assert wait_until(lambda: sim.autopilot.accepted_setpoints >= 10, 3)
            assert h.command("arm").ok and sim.autopilot.armed
            assert ep.rejected_unsigned == 0
    with running_sim("px4", signing_key=KEY) as (sim, ep, url):
        with running_bridge(bridge_config(url)) as h:                    # no key
            assert wait_until(lambda: h.node.personality == "px4", 5)
            h.bus.publisher(AttitudeSetpoint).put(_setpoint(0.05, time.monotonic_ns()))
            assert wait_until(lambda: ep.rejected_unsigned >= 10, 3)
            assert sim.autopilot.accepted_setpoints == 0
