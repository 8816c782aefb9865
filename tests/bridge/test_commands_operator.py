"""Operator verbs (issue 11 point 7; bridge/commands.py) with clear replies, answered when the
autopilot REPORTS the outcome (issue 10: an ACK is not enough). Against the scripted peer in
lockstep: arm / disarm wait for the reported armed state, land and hold for the reported mode.
In the whole lockstep stack (deploy/stacks/lockstep-injected.toml: sim, bridge, injected
estimator, fusion, the real MPC): ``cmd bridge takeoff`` / ``start`` are relayed to the MPC
only when the vehicle is armed in its offboard mode, and its reply comes back."""
from __future__ import annotations

from pathlib import Path

from bridge.link import mavlink
from schemas.mavlink_protocol import custom_mode
from services.runtime.lockstep import LockstepStack
from tests.bridge.lockstep_harness import MS, lockstep_bridge

STACK = Path(__file__).resolve().parents[2] / "deploy" / "stacks" / "lockstep-injected.toml"


def test_arm_is_answered_when_the_armed_state_is_reported_not_at_the_ack():
    with lockstep_bridge(follow_arm=False) as h:                     # ACKs arm, never reports armed
        t0 = h.now_ns()
        r = h.command("arm", timeout_s=10.0)
        assert not r.ok and r.message == ("arm: MAV_RESULT_ACCEPTED, but the autopilot still reports disarmed, "
                                          "mode POSCTL (armed expected)")
        assert h.now_ns() - t0 >= h.node.config.offboard_confirm_timeout_s * 1e9
        h.peer.follow_arm = True
        r = h.command("arm")
        assert r.ok and r.message == "arm: MAV_RESULT_ACCEPTED; armed reported" and h.peer.armed
        r = h.command("disarm")
        assert r.ok and r.message == "disarm: MAV_RESULT_ACCEPTED; disarmed reported" and not h.peer.armed


def test_land_and_hold_wait_for_the_reported_mode():
    with lockstep_bridge() as h:
        r = h.command("hold")
        assert r.ok and r.message == "mode AUTO.LOITER: MAV_RESULT_ACCEPTED; AUTO.LOITER reported"
        r = h.command("land")
        assert r.ok and r.message == "land: MAV_RESULT_ACCEPTED; AUTO.LAND reported"
    with lockstep_bridge(follow_modes=False) as h:
        r = h.command("land", timeout_s=10.0)
        assert not r.ok and "still reports disarmed, mode POSCTL (AUTO.LAND expected)" in r.message
    with lockstep_bridge(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mode="STABILIZE",
                         params={"GUID_OPTIONS": 0.0}) as h:
        r = h.command("hold")
        assert r.ok and h.peer.custom_mode == custom_mode("ardupilot", "ALT_HOLD")


def test_relayed_verbs_need_an_armed_offboard_vehicle_with_a_producer():
    with lockstep_bridge() as h:
        r = h.command("takeoff")
        assert not r.ok and r.message.startswith("takeoff refused: needs the vehicle armed (is False)")
        r = h.command("takeoff", "1.0")
        assert not r.ok and "climbs to the reference's start" in r.message and "--value is the climb time" in r.message
        token = h.stack.bus.declare_alive("mpc")
        h.peer.custom_mode, h.peer.armed = custom_mode("px4", "OFFBOARD"), True
        h.peer.heartbeat()
        h.run_for(0.01)
        t0 = h.now_ns()
        r = h.command("start", timeout_s=10.0)                         # nobody answers on cmd/mpc here
        assert not r.ok and r.message == "start: no reply from mpc"
        assert h.now_ns() == -(-(t0 + 3000 * MS) // (20 * MS)) * 20 * MS   # command_timeout_s x 3, at the next tick
        token.undeclare()


def _height(sim: object) -> float:
    return sim.physics.ground_d_m - sim.state().position_ned_m[2]  # type: ignore[attr-defined]


def test_takeoff_and_start_through_the_bridge_fly_the_whole_lockstep_stack():
    with LockstepStack.from_file(STACK) as stack:
        stack.run_for(2.0)
        sim = stack.nodes["sim"].sim  # type: ignore[attr-defined]
        off = stack.command("bridge", "offboard")
        assert off is not None and off.ok
        arm = stack.command("bridge", "arm")
        assert arm is not None and arm.ok and arm.message.endswith("armed reported")
        r = stack.command("bridge", "takeoff", value=3.0)
        assert r is not None and r.ok and r.message.startswith("mpc: take-off"), r
        stack.run_for(5.0)
        assert _height(sim) > 0.5
        r = stack.command("bridge", "start")
        assert r is not None and r.ok and r.message.startswith("mpc: the reference starts"), r
        stack.run_for(2.0)
        r = stack.command("bridge", "land")
        assert r is not None and r.ok and r.message == "land: MAV_RESULT_ACCEPTED; AUTO.LAND reported"
