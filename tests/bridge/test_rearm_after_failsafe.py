"""Issue 17 items 1 and 2 against the sim's PX4 autopilot in lockstep: after a failsafe
landing and disarm, PX4 reports OFFBOARD again; a re-arm then must not fly away, and
arming with no setpoint producer never climbs. Nothing but idle thrust reaches a disarmed or
freshly armed vehicle until a live producer's setpoint has been applied after the arm."""
from __future__ import annotations

from typing import Any

from schemas.messages import AttitudeSetpoint
from tests.bridge.lockstep_harness import MS, lockstep_config, lockstep_sim_bridge


class Sent:
    """Every SET_ATTITUDE_TARGET the bridge sends, with its stack-time instant (the real send
    runs; this only records)."""

    def __init__(self, stack: Any, bridge: Any) -> None:
        self.stack = stack
        self.items: list[tuple[int, Any]] = []
        real = bridge.link.send_attitude_target

        def send(sp: Any, now_ns: int) -> bool:
            self.items.append((now_ns, sp))
            return real(sp, now_ns)
        bridge.link.send_attitude_target = send

    def since(self, t_ns: int) -> list[tuple[int, Any]]:
        return [(t, sp) for t, sp in self.items if t >= t_ns]


def _height_m(sim: Any) -> float:
    return sim.physics.ground_d_m - sim.state().position_ned_m[2]


def _run_until(stack: Any, pred: Any, timeout_s: float) -> bool:
    return stack.run_until(stack.now_ns() + int(timeout_s * 1e9), pred) or bool(pred())


def _fly(stack: Any, seconds: float, thrust_accel: float, frame: list[int]) -> None:
    """A producer's setpoints at 50 Hz, each applied 20 ms after it is sent."""
    pub = stack.bus.publisher(AttitudeSetpoint)
    for _ in range(int(seconds * 50)):
        frame[0] += 1
        pub.put(AttitudeSetpoint(roll_rad=0.0, pitch_rad=0.0, thrust_accel_mps2=thrust_accel,
                                 apply_at_ns=stack.now_ns() + 20 * MS, frame_seq=frame[0]))
        stack.run_for(0.02)


def _reply(stack: Any, verb: str, argument: str = "") -> Any:
    r = stack.command("bridge", verb, argument, timeout_s=6.0)
    assert r is not None, f"no reply to {verb}"
    return r


def test_rearm_after_a_failsafe_landing_in_offboard_streams_idle_until_a_new_setpoint():
    cfg = lockstep_config(critical_services=["mpc"], stale_after_s=5.0, safe_mode_after_s=0.5)
    with lockstep_sim_bridge("px4", cfg) as (stack, sim, bridge):
        sent, frame = Sent(stack, bridge), [0]
        token = stack.bus.declare_alive("mpc")
        assert _reply(stack, "offboard").ok and _reply(stack, "arm").ok
        _fly(stack, 1.0, 2.0, frame)                                    # climb
        _fly(stack, 0.5, 0.0, frame)
        assert _height_m(sim) > 0.3
        token.undeclare()                                               # the MPC dies: dead:mpc
        assert _run_until(stack, lambda: bridge.failsafe.safe_mode_reported, 3.0)
        assert sim.autopilot.mode.name == "AUTO.LAND"
        assert _run_until(stack, lambda: not sim.autopilot.armed, 30.0)  # landed, disarmed (COM_DISARM_LAND)
        # what real PX4 reports after it; disarmed, it runs no offboard-loss failsafe (the sim does:
        # COM_OF_LOSS_T made long enough for the test)
        assert sim.autopilot.params.set("COM_OF_LOSS_T", 30.0)
        sim.autopilot.enter(sim.autopilot.mode_named("OFFBOARD"))
        stack.run_for(1.1)                                              # its next 1 Hz HEARTBEAT
        assert bridge.fcu.ap.offboard and not bridge.fcu.ap.armed
        r = _reply(stack, "arm")
        assert not r.ok and "failsafe dead:mpc latched" in r.message and not sim.autopilot.armed
        assert not _reply(stack, "reset_failsafe").ok and _reply(stack, "reset_failsafe", "force").ok
        t_reset = stack.now_ns()
        stack.bus.declare_alive("mpc")                                  # a restarted MPC, nothing sent yet
        r = _reply(stack, "arm")
        assert r.ok and "armed reported" in r.message and sim.autopilot.armed
        t_arm = stack.now_ns()
        stack.run_for(5.0)
        assert all(sp.thrust == 0.0 for _, sp in sent.since(t_reset))   # idle only: no old setpoint, no hover
        assert len(sent.since(t_arm)) >= 5 * 50 and _height_m(sim) < 0.01 and sim.state().on_ground
        t_new = stack.now_ns()
        _fly(stack, 0.1, 0.5, frame)                                    # the producer's first setpoint after the arm
        first = next((t, sp) for t, sp in sent.since(t_new) if sp.thrust > 0.0)
        assert first[0] == t_new + 20 * MS                              # streamed from its apply_at on


def test_arming_with_no_setpoint_producer_never_climbs():
    with lockstep_sim_bridge("px4", lockstep_config(stale_after_s=5.0)) as (stack, sim, bridge):
        sent = Sent(stack, bridge)
        assert _reply(stack, "offboard").ok
        r = _reply(stack, "arm")                                        # allowed: idle stream, no lift
        assert r.ok and sim.autopilot.armed
        t_arm = stack.now_ns()
        stack.run_for(10.0)
        assert sent.since(t_arm) and all(sp.thrust == 0.0 for _, sp in sent.since(t_arm))
        assert sim.state().on_ground and abs(_height_m(sim)) < 0.01
        r = _reply(stack, "takeoff")
        assert not r.ok and "producer 'mpc' alive (is False)" in r.message
