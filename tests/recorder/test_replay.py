"""`contractflight replay`: the recorded flight's estimates and MPC commands replayed into a
fresh bus (a lockstep stack holding only a new MPC node) make that MPC publish the very
setpoint sequence of the flight, at the same stack times; replayed over Zenoh by a
process, the setpoints arrive in their order, whole."""
from __future__ import annotations

import argparse

import msgspec

from schemas.messages import AttitudeSetpoint
from schemas.stack import load_stack
from services.recorder.mcap_reader import bus_messages, read_recording
from services.recorder.replay import ReplayConfig, ReplayNode
from services.runtime.lockstep import LockstepStack
from tests.bus_probe import BusProbe
from tests.procs import spawn, stop
from tests.recorder.flights import STACK


def _recorded_setpoints(path) -> list[tuple[int, AttitudeSetpoint]]:
    return [(r.log_time_ns, r.msg) for r in read_recording(path, ["cf/v1/control/setpoint"])]


def test_replayed_estimates_and_commands_make_a_fresh_mpc_publish_the_same_setpoints(recorded_flight):
    cfg = load_stack(STACK)
    only_mpc = msgspec.structs.replace(cfg, services=[cfg.service("mpc")])
    stack = LockstepStack(only_mpc, STACK)
    replay = ReplayNode(stack.stack, ReplayConfig(file=str(recorded_flight.path),
                                                  topics=["state/estimate", "cmd/mpc"]),
                        argparse.Namespace(), clock=stack.clock)
    stack.add("replay", replay)
    got: list[tuple[int, AttitudeSetpoint]] = []
    stack.tap(AttitudeSetpoint, lambda m: got.append((stack.now_ns(), m)))
    with stack:
        stack.run_until(replay.end_ns + 1)
        assert replay.done
    want = _recorded_setpoints(recorded_flight.path)
    assert len(want) > 400
    assert got == want


def test_replay_process_republishes_the_setpoints_over_zenoh_in_order(recorded_flight):
    want = [m for k, m in bus_messages(recorded_flight.path, ["cf/v1/control/setpoint"])]
    with BusProbe("vrp") as probe:
        got = probe.collect(AttitudeSetpoint)
        proc = spawn("replay", str(recorded_flight.path), "--topic", "control/setpoint", "--speed", "20",
                     "--delay", "1.0", "--from-vehicle", "v1", "--vehicle", "vrp", "--connect", probe.endpoint)
        try:
            rc = proc.wait(120)    # the process ends with its recording
            assert got.wait_for(lambda ms: len(ms) >= len(want), 10.0)
        finally:
            stop(proc)
    assert rc == 0, proc.stdout.read() if proc.stdout else rc
    assert got.messages() == want   # reliable CONTROL topic: each one, in order


def test_replay_cli_in_lockstep_feeds_the_stack_files_nodes(recorded_flight, tmp_path, capsys):
    from pathlib import Path

    from services.recorder.replay import main

    root = Path(__file__).resolve().parents[2]
    stack = tmp_path / "mpc-only.toml"
    stack.write_text(f'vehicle = "v1"\nclock = "lockstep"\n\n[[services]]\nname = "mpc"\ncommand = "mpc"\n'
                     f'config = "{root}/deploy/mpc.toml"\nargs = ["run"]\n')
    n = sum(1 for _ in bus_messages(recorded_flight.path, ["cf/v1/state/estimate", "cf/v1/cmd/mpc"]))
    assert main([str(recorded_flight.path), "--lockstep", "--stack", str(stack),
                 "--topic", "state/estimate", "--topic", "cmd/mpc"]) == 0
    assert f"replayed {n} messages" in capsys.readouterr().out
    assert main([str(recorded_flight.path), "--lockstep"]) == 2     # no stack to feed
