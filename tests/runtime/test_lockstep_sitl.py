"""The shipped lockstep SITL stack (deploy/stacks/lockstep-injected.toml: sim, bridge over
the in-process MAVLink pipe, injected estimator, fusion, MPC), all real nodes, driven only
through commands: armed, offboard, take-off; run twice, it publishes the same messages in
the same order, bit for bit (except OSQP's measured solve times)."""
from __future__ import annotations

from pathlib import Path

import msgspec

from schemas.codec import codec_for
from schemas.messages import ControllerStatus
from services.runtime.lockstep import LockstepStack

STACK = Path(__file__).resolve().parents[2] / "deploy/stacks/lockstep-injected.toml"


def _fly() -> tuple[list[tuple[str, bytes]], list[str], dict[str, int]]:
    stack = LockstepStack.from_file(STACK, check_encoding=True)
    stack.start()
    out: list[tuple[str, bytes]] = []

    def record(key: str, msg) -> None:
        if isinstance(msg, ControllerStatus):   # OSQP's own run time: a wall-clock measurement
            msg = msgspec.structs.replace(msg, solve_time_s=[])
        out.append((key, codec_for(type(msg)).encode(msg)))

    stack.tap_all(record)
    stack.run_for(1.0)
    replies = []
    for service, verb in (("bridge", "arm"), ("bridge", "offboard"), ("mpc", "takeoff")):
        reply = stack.command(service, verb, timeout_s=10.0)
        assert reply is not None and reply.ok, (service, verb, reply)
        replies.append(f"{service} {verb}: {reply.message} at {reply.stamp_ns}")
    stack.run_for(3.0)
    errors = stack.callback_errors()
    stack.close()
    return out, replies, errors


def test_the_lockstep_sitl_stack_flies_on_commands_and_repeats_itself_exactly():
    first, replies, errors = _fly()
    assert errors == {name: 0 for name in errors} and set(errors) == {"sim", "bridge", "vo", "fusion", "mpc"}
    keys = {k for k, _ in first}
    assert {"cf/v1/fcu/imu", "cf/v1/sim/truth", "cf/v1/vo/estimate", "cf/v1/state/estimate",
            "cf/v1/control/setpoint", "cf/v1/fcu/status"} <= keys
    second, replies2, _ = _fly()
    assert replies == replies2
    assert len(first) == len(second) and first == second
