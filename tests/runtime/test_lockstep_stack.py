"""The real fusion and MPC nodes composed from a stack file in lockstep, fed by a small
sensor node (a hover at 1 m with seeded noise): setpoints come out at t_s,k + delta_k,
commands work, and the same stack run twice publishes the same messages in the same
order, bit for bit (except OSQP's own measured solve times)."""
from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import pytest

from schemas.codec import codec_for
from schemas.messages import (
    AttitudeSample,
    AttitudeSetpoint,
    Contract,
    ControllerStatus,
    ImuSample,
    RangeSample,
    StateEstimate,
    VoEstimate,
)
from schemas.profile import load_profile
from schemas.stack import StackError
from services.mpc.latency import apply_at_ns
from services.runtime.lockstep import LockstepStack
from services.runtime.node import Node

REPO = Path(__file__).resolve().parents[2]
MS = 1_000_000
#: fields that are wall-clock measurements by definition (OSQP's run time), not stack behaviour
WALL_CLOCK_FIELDS = {ControllerStatus: ("solve_time_s",)}


def _stack_file(tmp_path: Path, extra: str = "") -> Path:
    path = tmp_path / "lockstep.toml"
    path.write_text(f'''
vehicle = "ls"
clock = "lockstep"
[[services]]
name = "router"
command = "router"
[[services]]
name = "fusion"
command = "fusion"
config = "{REPO / 'deploy/fusion.toml'}"
[[services]]
name = "mpc"
command = "mpc"
config = "{REPO / 'deploy/mpc.toml'}"
args = ["run"]
{extra}''')
    return path


class HoverSensors(Node):
    """IMU + attitude at 250 Hz, range at 50 Hz, a VO estimate per 50 ms frame released at
    stamp + the contract's delta; seeded noise around a hover at 1 m."""

    service = "sensors"

    def setup(self) -> None:
        self.rng = np.random.default_rng(self.config)
        self.profile = load_profile(REPO / "deploy/profiles/paper-odroid-svo.toml")
        self.mode = self.profile.modes[3]
        self.frame = 0
        self.pub_imu, self.pub_att = self.publisher(ImuSample), self.publisher(AttitudeSample)
        self.pub_range, self.pub_vo = self.publisher(RangeSample), self.publisher(VoEstimate)
        self.subscribe(Contract, self.on_contract)
        self.every(0.004, self.imu)
        self.every(0.020, self.range)
        self.every(0.050, self.camera)

    def on_contract(self, c: Contract) -> None:
        self.mode = next(m for m in self.profile.modes if m.id == c.mode_id)

    def imu(self, now: int) -> None:
        n = [float(v) for v in self.rng.normal(0.0, 0.02, 3)]
        self.pub_att.put(AttitudeSample(stamp_ns=now, q_wxyz=(1.0, 0.0, 0.0, 0.0)))
        self.pub_imu.put(ImuSample(stamp_ns=now, accel_mps2=(n[0], n[1], -9.81 + n[2]), gyro_radps=(0.0, 0.0, 0.0)))

    def range(self, now: int) -> None:
        self.pub_range.put(RangeSample(stamp_ns=now, distance_m=1.0 + float(self.rng.normal(0.0, 0.005))))

    def camera(self, now: int) -> None:
        mode, k = self.mode, self.frame
        self.frame += 1
        delta_ns = int(round(mode.delta_s * 1e9))
        p = [float(v) for v in self.rng.normal(0.0, 0.01, 3) + (0.0, 0.0, -1.0)]
        est = VoEstimate(stamp_ns=now, frame_seq=k, position_ned_m=(p[0], p[1], p[2]), velocity_ned_mps=(0.0, 0.0, 0.0),
                         covariance=np.diag([1e-4] * 3 + [1e-2] * 3).ravel().tolist(), mode_id=mode.id,
                         compute_time_s=mode.delta_s, deadline_s=mode.delta_s, deadline_met=True,
                         has_velocity=False, source="injected")
        self.at(now + delta_ns, lambda t: self.pub_vo.put(est))


def _flying(tmp_path: Path, seed: int = 1) -> LockstepStack:
    """The stack started, 0.2 s of sensors, then the MPC told to start its reference."""
    stack = LockstepStack.from_file(_stack_file(tmp_path), check_encoding=True)
    stack.add("sensors", HoverSensors(stack.stack, seed, clock=stack.clock))
    stack.start()
    stack.run_for(0.2)
    reply = stack.command("mpc", "start")
    assert reply is not None and reply.ok, reply
    return stack


def test_the_real_fusion_and_mpc_nodes_fly_a_hover_in_lockstep(tmp_path):
    stack = _flying(tmp_path)
    assert list(stack.nodes) == ["fusion", "mpc", "sensors"]   # the router entry runs no node
    setpoints: list[AttitudeSetpoint] = []
    frames: list[StateEstimate] = []
    stack.tap(AttitudeSetpoint, setpoints.append)
    stack.tap(StateEstimate, frames.append)
    stack.run_for(2.0)
    pong = stack.command("fusion", "ping")
    assert pong is not None and pong.message == "pong"
    assert stack.callback_errors() == {"fusion": 0, "mpc": 0, "sensors": 0}
    assert len(setpoints) >= 30 and all(f.kind == "frame" for f in frames)
    sensors = stack.nodes["sensors"]
    assert isinstance(sensors, HoverSensors)
    mpc_config = stack.nodes["mpc"].config
    delta = {m.id: m.delta_s for m in sensors.profile.modes}
    for sp in setpoints:   # LET: u_k applies at t_s,k + delta_k + L of the mode it was computed for
        assert sp.apply_at_ns == apply_at_ns(sp.stamp_ns, delta[sp.mode_id], mpc_config.downstream_latency_s)
    tilt = mpc_config.inputs.tilt_max_rad
    assert all(abs(sp.roll_rad) <= tilt and abs(sp.pitch_rad) <= tilt for sp in setpoints)
    stack.close()


def _record(tmp_path: Path) -> list[tuple[str, bytes]]:
    stack = _flying(tmp_path)
    out: list[tuple[str, bytes]] = []

    def record(key: str, msg) -> None:
        blank = {f: None for f in WALL_CLOCK_FIELDS.get(type(msg), ())}
        if blank:
            msg = msgspec.structs.replace(msg, **blank)
        out.append((key, codec_for(type(msg)).encode(msg)))

    stack.tap_all(record)
    stack.run_for(1.5)
    stack.command("mpc", "ping")
    stack.run_for(0.5)
    stack.close()
    return out


def digest(tmp_dir: str) -> str:
    """sha256 of every message (key and bytes) of a recorded run (for a fresh process)."""
    import hashlib

    h = hashlib.sha256()
    for key, data in _record(Path(tmp_dir)):
        h.update(key.encode() + b"\0" + data)
    return h.hexdigest()


def test_the_same_run_in_two_processes_with_different_hash_seeds_is_identical(tmp_path):
    import os
    import subprocess
    import sys

    digests = []
    for seed in ("1", "2"):
        out = subprocess.run([sys.executable, "-c", "import sys; from tests.runtime.test_lockstep_stack import "
                              f"digest; print(digest({str(tmp_path)!r}))"], cwd=REPO, capture_output=True,
                             text=True, timeout=600, env=dict(os.environ, PYTHONHASHSEED=seed, CF_LOG="WARNING"))
        assert out.returncode == 0, out.stderr[-2000:]
        digests.append(out.stdout.split()[-1])
    assert digests[0] == digests[1] and len(digests[0]) == 64


def test_the_same_stack_run_twice_publishes_the_same_messages_in_the_same_order(tmp_path):
    first, second = _record(tmp_path), _record(tmp_path)
    keys = {k for k, _ in first}
    assert {"cf/ls/state/estimate", "cf/ls/control/setpoint", "cf/ls/control/status", "cf/ls/vo/contract",
            "cf/ls/health/mpc", "cf/ls/cmd/mpc/reply"} <= keys
    assert len(first) > 1000
    assert first == second


def test_a_node_that_fails_in_setup_stops_the_ones_already_started(tmp_path):
    path = _stack_file(tmp_path)
    stack = LockstepStack.from_file(path, configs={"mpc": msgspec.structs.replace(
        stack_config_mpc(), profile_path=str(tmp_path / "missing.toml"))})
    seen: list = []
    stack.bus.watch_liveliness(lambda s, a: seen.append((s, a)))
    with pytest.raises(Exception, match="missing.toml"):
        stack.start()
    assert seen == [("fusion", True), ("fusion", False)]


def stack_config_mpc():
    from services.mpc.config import load_mpc_config

    return load_mpc_config(REPO / "deploy/mpc.toml")


def test_bad_entries_are_stack_errors_naming_file_service_and_field(tmp_path):
    def entry(name: str, **fields: str) -> str:
        return f'[[services]]\nname = "{name}"\n' + "".join(f"{k} = {v}\n" for k, v in fields.items())

    with pytest.raises(StackError, match=r"service 'x': command = 'fly'"):
        LockstepStack.from_file(_stack_file(tmp_path, entry("x", command='"fly"')))
    with pytest.raises(StackError, match=r"service 'f2': config = 'nope.toml': no such file"):
        LockstepStack.from_file(_stack_file(tmp_path, entry("f2", command='"fusion"', config='"nope.toml"')))
    with pytest.raises(StackError, match=r"service 'f3': args = \['--bogus'\]: unrecognized arguments"):
        LockstepStack.from_file(_stack_file(tmp_path, entry("f3", command='"fusion"', args='["--bogus"]')))
    with pytest.raises(StackError, match=r"overrides for \['mcp'\]: no such service"):
        LockstepStack.from_file(_stack_file(tmp_path), args={"mcp": ["--profile", "x.toml"]})
    with pytest.raises(StackError, match=r"service 'fusion': name = 'fusion': duplicate service name"):
        LockstepStack.from_file(_stack_file(tmp_path, entry("fusion", command='"fusion"')))
