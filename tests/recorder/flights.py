"""A recorded SITL flight for the recorder's tests: the lockstep SITL stack
(deploy/stacks/lockstep-injected.toml: sim with a PX4 personality over in-process MAVLink,
bridge, injected estimator, fusion, MPC) with ``record = true``: connect, offboard, arm,
take off, fly the reference, until ``duration_s`` of stack time."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import msgspec

from schemas.stack import load_stack
from services.runtime.lockstep import LockstepStack

STACK = "deploy/stacks/lockstep-injected.toml"
TAKEOFF_S = 3.0


def fly_recorded(record_dir: Path, duration_s: float = 30.0, stack_file: str = STACK,
                 midway: tuple[float, Callable[[LockstepStack], None]] | None = None,
                 on_stack: Callable[[LockstepStack], object] | None = None) -> LockstepStack:
    """Fly it; returns the (closed) stack; the recording is the one file in ``record_dir``.
    ``midway = (t_s, fn)``: fn(stack) once the stack clock reaches t_s (after the start);
    ``on_stack(stack)`` before it starts (e.g. a tap)."""
    stack_cfg = msgspec.structs.replace(load_stack(stack_file), record=True, record_dir=str(record_dir))
    stack = LockstepStack(stack_cfg, stack_file)
    connected: list[bool] = []
    stack.tap("fcu/status", lambda s: connected.append(s.connected))
    if on_stack is not None:
        on_stack(stack)
    with stack:
        assert stack.run_for(10.0, stop=lambda: bool(connected) and connected[-1]), "no autopilot"
        for service, verb, value in (("bridge", "offboard", 0.0), ("bridge", "arm", 0.0),
                                     ("mpc", "takeoff", TAKEOFF_S)):
            reply = stack.command(service, verb, value=value)
            assert reply is not None and reply.ok, (service, verb, reply)
        stack.run_for(TAKEOFF_S + 1.0)
        reply = stack.command("mpc", "start")
        assert reply is not None and reply.ok, reply
        if midway is not None:
            stack.run_until(int(midway[0] * 1e9))
            midway[1](stack)
        stack.run_until(int(duration_s * 1e9))
    return stack


def the_recording(record_dir: Path) -> Path:
    files = sorted(record_dir.glob("*.mcap"))
    assert len(files) == 1, files
    return files[0]
