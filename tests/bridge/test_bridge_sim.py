"""The bridge node against the sim's MAVLink autopilot (services/sim).

In lockstep (the way `contractflight experiment` composes them: one stack, an in-process
MAVLink pipe, the stepped clock), exactly: discovery and the hover-thrust parameter, PX4
offboard entry after the pre-stream, a setpoint acting in the sim from exactly its
apply_at, telemetry rates and stamps, the failsafe's safe-mode request landing the
vehicle, signing. Over real sockets with the sim paced in real time (PX4 on UDP as PX4
SITL's offboard link, ArduPilot on TCP as ArduPilot SITL's 5760): the same conversation
works on those transports (no wall-clock speed is asserted there)."""
from __future__ import annotations

import math
import time
from typing import Any

import msgspec
import pytest

from bridge.config import LinkConfig
from schemas.messages import AttitudeSample, AttitudeSetpoint, CommandReply, ImuSample, RangeSample
from services.runtime.liveliness import declare_alive
from tests.bridge.harness import bridge_config, running_bridge, running_sim, wait_until
from tests.bridge.lockstep_harness import MS, lockstep_config, lockstep_sim_bridge

KEY = "c0ffee" * 10 + "abcd"                     # 64 hex chars


def _setpoint(roll: float, apply_at_ns: int, frame_seq: int, thrust_accel: float = 0.0) -> AttitudeSetpoint:
    return AttitudeSetpoint(roll_rad=roll, pitch_rad=0.0, thrust_accel_mps2=thrust_accel, apply_at_ns=apply_at_ns,
                            frame_seq=frame_seq)


def _run_until(stack: Any, pred: Any, timeout_s: float) -> bool:
    return stack.run_until(stack.now_ns() + int(timeout_s * 1e9), pred) or bool(pred())


def _endpoint(stack: Any) -> Any:
    return stack.nodes["sim"].endpoint


def _command(stack: Any, verb: str) -> CommandReply:
    """The bridge's reply, the stack run until it came."""
    reply = stack.command("bridge", verb)
    assert reply is not None, f"no reply to {verb!r}"
    return reply


def test_lockstep_px4_offboard_after_prestream_arm_and_a_setpoint_acting_from_exactly_apply_at():
    with lockstep_sim_bridge("px4", lockstep_config(stale_after_s=5.0)) as (stack, sim, bridge):
        assert bridge.fcu.personality == "px4"
        assert bridge.fcu.mapper.cfg.hover_thrust == pytest.approx(sim.autopilot.hover_thrust)   # MPC_THR_HOVER
        t0 = stack.now_ns()
        r = _command(stack, "offboard")
        assert r.ok, r
        assert stack.now_ns() - t0 >= bridge.config.offboard_prestream_s * 1e9        # streamed first
        assert sim.autopilot.mode.name == "OFFBOARD"
        stack.bus.declare_alive("mpc")                                   # the producer: its setpoints are streamed
        r = _command(stack, "arm")
        assert r.ok and sim.autopilot.armed and "armed reported" in r.message
        pub = stack.bus.publisher(AttitudeSetpoint)
        at = stack.now_ns() + 40 * MS
        pub.put(_setpoint(0.1, at, frame_seq=1, thrust_accel=0.3))
        stack.run_until(at - 1)
        assert sim.autopilot.active is None or sim.autopilot.active.q_wxyz[1] == pytest.approx(0.0, abs=1e-6)
        stack.run_until(at)
        active = sim.autopilot.active
        assert active is not None and active.q_wxyz[1] == pytest.approx(math.sin(0.05), abs=1e-6)
        assert active.thrust == pytest.approx(bridge.fcu.mapper.map(0.1, 0.0, 0.3).thrust, rel=1e-6)
        stack.run_for(1.1)                                               # the sim's next 1 Hz HEARTBEAT
        assert bridge.fcu.ap.offboard and bridge.fcu.ap.armed and bridge.fcu.ap.mode == "OFFBOARD"


def test_lockstep_ardupilot_telemetry_rates_and_stamps_on_the_stack_clock():
    got: dict[type, list[tuple[int, Any]]] = {ImuSample: [], AttitudeSample: [], RangeSample: []}
    with lockstep_sim_bridge("ardupilot", start_s=0.0) as (stack, sim, bridge):
        for kind, series in got.items():
            stack.tap(kind, lambda m, s=series: s.append((stack.now_ns(), m)))  # type: ignore[misc]
        stack.run_for(1.0)                                               # discovery, stream rates asked
        assert bridge.fcu.personality == "ardupilot" and bridge.fcu.ap.mode == "STABILIZE"
        assert bridge.fcu.mapper.semantics == "climb_rate"               # GUID_OPTIONS bit 3 clear in the sim
        for series in got.values():
            series.clear()
        stack.run_for(2.0)
        imu, att, rng = (list(got[k]) for k in (ImuSample, AttitudeSample, RangeSample))
        r = _command(stack, "offboard")
        assert r.ok and sim.autopilot.mode.name == "GUIDED_NOGPS"
    assert (len(imu), len(att), len(rng)) == (400, 200, 40)            # 200 / 100 / 20 Hz for 2 s
    for series in (imu, att, rng):
        stamps = [m.stamp_ns for _, m in series]
        assert stamps == sorted(stamps)
        assert all(0 <= t - m.stamp_ns <= 5 * MS for t, m in series)    # sampled <= 5 ms (a physics step) before
    assert imu[-1][1].accel_mps2[2] == pytest.approx(-9.8, abs=0.5)     # at rest: -g on body z
    d = rng[-1][1].distance_m
    assert (math.isnan(d) or d < 0.5) and rng[-1][1].max_m > 1.0
    assert att[-1][1].q_wxyz[0] == pytest.approx(1.0, abs=0.01)


def test_lockstep_stale_setpoints_make_the_px4_sim_land_via_the_bridges_request():
    cfg = lockstep_config(stale_after_s=0.25, safe_mode_after_s=0.3)
    with lockstep_sim_bridge("px4", cfg) as (stack, sim, bridge):
        assert _command(stack, "offboard").ok and sim.autopilot.mode.name == "OFFBOARD"
        assert _command(stack, "arm").ok
        pub = stack.bus.publisher(AttitudeSetpoint)
        for k in range(10):
            pub.put(_setpoint(0.0, stack.now_ns() + 20 * MS, frame_seq=k + 1))
            stack.run_for(0.02)
        assert _run_until(stack, lambda: bridge.failsafe.reason == "stale_setpoint", 1.0)
        t_fs = bridge.failsafe.since_ns
        assert sim.autopilot.mode.name == "OFFBOARD"                     # level hover streamed first
        assert _run_until(stack, lambda: sim.autopilot.mode.name == "AUTO.LAND", 3.0)
        assert stack.now_ns() - t_fs <= 300 * MS + 20 * MS               # safe_mode_after_s, one stream tick
        stack.run_for(0.3)
        assert "AUTO.LAND" in bridge.fcu.text
        assert sim.autopilot.failsafe == ""                              # the autopilot's own did not fire


def test_lockstep_signed_sim_accepts_the_signed_bridge_and_ignores_an_unsigned_one(tmp_path):
    key_file = tmp_path / "mavlink.key"
    key_file.write_text(KEY + "\n")
    cfg = lockstep_config()
    signed = msgspec.structs.replace(cfg, link=msgspec.structs.replace(cfg.link, signing_key_file=str(key_file)))
    with lockstep_sim_bridge("px4", signed, sim_args=("--signing-key-file", str(key_file))) as (stack, sim, bridge):
        assert bridge.fcu.personality == "px4"
        assert _command(stack, "offboard").ok                           # streams (idle) first: signed, accepted
        assert sim.autopilot.accepted_setpoints >= 10
        assert _command(stack, "arm").ok and sim.autopilot.armed
        assert _endpoint(stack).rejected_unsigned == 0
    with lockstep_sim_bridge("px4", cfg, sim_args=("--signing-key-file", str(key_file))) as (stack, sim, bridge):
        assert not _command(stack, "offboard").ok                       # never answered: unsigned
        assert _endpoint(stack).rejected_unsigned >= 10
        assert sim.autopilot.accepted_setpoints == 0


def test_px4_sim_over_udp_discovery_offboard_arm_and_a_setpoint():
    with running_sim("px4") as (sim, ep, url), running_bridge(bridge_config(url, stale_after_s=2.0)) as h:
        assert wait_until(lambda: h.node.fcu.personality == "px4", 10)
        assert wait_until(lambda: h.node.fcu.mapper.cfg.hover_thrust == pytest.approx(sim.autopilot.hover_thrust), 10)
        r = h.command("offboard", timeout_s=15)
        assert r is not None and r.ok, r
        assert sim.autopilot.mode.name == "OFFBOARD"
        r = h.command("arm", timeout_s=10)
        assert r.ok and sim.autopilot.armed
        token = declare_alive(h.session, h.vehicle, "mpc")                 # the producer: its setpoints go out
        assert wait_until(lambda: h.node.failsafe.producer_alive, 10)
        h.bus.publisher(AttitudeSetpoint).put(_setpoint(0.1, time.monotonic_ns() + 40 * MS, 1, thrust_accel=0.3))
        assert wait_until(lambda: sim.autopilot.active is not None and sim.autopilot.active.q_wxyz[1]
                          == pytest.approx(math.sin(0.05), abs=1e-5), 10)
        token.undeclare()
        assert wait_until(lambda: h.last_status().offboard and h.last_status().armed, 10)


def test_ardupilot_sim_over_tcp_discovery_telemetry_and_guided_nogps():
    imu: list[ImuSample] = []
    with running_sim("ardupilot") as (sim, ep, url), running_bridge(bridge_config(url)) as h:
        h.bus.subscribe(ImuSample, imu.append)
        assert wait_until(lambda: h.node.fcu.personality == "ardupilot", 10)
        assert wait_until(lambda: h.last_status().mode == "STABILIZE", 10)
        assert wait_until(lambda: len(imu) > 10, 10)
        assert imu[-1].accel_mps2[2] == pytest.approx(-9.8, abs=0.5)      # at rest: -g on body z
        r = h.command("offboard", timeout_s=10)
        assert r.ok and sim.autopilot.mode.name == "GUIDED_NOGPS"


def test_signed_sim_over_udp_accepts_the_signed_bridge(tmp_path):
    key_file = tmp_path / "mavlink.key"
    key_file.write_text(KEY + "\n")
    with running_sim("px4", signing_key=KEY) as (sim, ep, url):
        cfg = msgspec.structs.replace(bridge_config(url), link=LinkConfig(url=url, signing_key_file=str(key_file)))
        with running_bridge(cfg) as h:
            assert wait_until(lambda: h.node.fcu.personality == "px4", 10)
            r = h.command("offboard", timeout_s=15)                       # streams (idle) first, signed
            assert r is not None and r.ok, r
            assert wait_until(lambda: sim.autopilot.accepted_setpoints >= 10, 10)
            assert ep.rejected_unsigned == 0
