"""Lockstep harness of the bridge: the real BridgeNode on the in-process bus, served by the
stack's deterministic executor on the stepped clock (services/runtime/lockstep.py), talking
real MAVLink 2 bytes (CRC, optional signing) over an ``inproc:`` pipe to a scripted
autopilot peer: ``PeerNode``, a node of the same stack that records every message the
bridge sends with its stack-time instant, answers COMMAND_LONG with a chosen
COMMAND_ACK result, serves parameters, and sends what the test gives it. No wall clock
anywhere: every instant a test asserts is exact.

The sim's own autopilot (services/sim) runs in the same way in tests/bridge/test_bridge_sim.py.
"""
from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec

from bridge.config import BridgeConfig, FailsafeConfig, LinkConfig
from bridge.link import mavlink
from bridge.node import BridgeNode
from schemas.mavlink_protocol import OFFBOARD_MODE, PX4, custom_mode, px4_custom_mode, signing_key
from schemas.messages import AttitudeSetpoint, CommandReply, VehicleStatus
from schemas.stack import ServiceSpec, StackConfig
from services.runtime import mavlink_pipe
from services.runtime.lockstep import LockstepStack
from services.runtime.node import NoConfig, Node

PIPE = "bt-fcu"
MS = 1_000_000
DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def lockstep_config(**failsafe: Any) -> BridgeConfig:
    """Defaults on the test pipe; failsafe fields overridden (critical: none unless given)."""
    fs = {"critical_services": [], **failsafe}
    return BridgeConfig(link=LinkConfig(url=f"inproc:{PIPE}"), failsafe=FailsafeConfig(**fs))


class _PipeWriter:
    def __init__(self, end: Any) -> None:
        self.end = end

    def write(self, data: bytes) -> None:
        self.end.send(bytes(data))


class PeerNode(Node):
    """A scripted autopilot on the autopilot end of the pipe (see the module doc).

    ack_result: COMMAND_ACK result for every COMMAND_LONG (None: never answer).
    follow_modes: an accepted DO_SET_MODE (or NAV_LAND) changes the mode this peer's HEARTBEAT
    reports; follow_arm: an accepted ARM_DISARM changes the armed state it reports.
    params: served by PARAM_REQUEST_READ and changed by PARAM_SET (echoed, as the protocol says).
    cut: the link is cut (nothing sent, nothing received) while True."""

    service = "peer"

    def __init__(self, stack: StackConfig, clock: Any, autopilot: int = mavlink.MAV_AUTOPILOT_PX4,
                 ack_result: int | None = mavlink.MAV_RESULT_ACCEPTED, mode: str = "POSCTL",
                 follow_modes: bool = True, params: dict[str, float] | None = None, key: str = "",
                 follow_arm: bool = True) -> None:
        super().__init__(stack, NoConfig(), clock=clock)
        self.autopilot, self.ack_result, self.follow_modes = autopilot, ack_result, follow_modes
        self.follow_arm = follow_arm
        self.personality = PX4 if autopilot == mavlink.MAV_AUTOPILOT_PX4 else "ardupilot"
        self.custom_mode = custom_mode(self.personality, mode)
        self.params = dict(params or {})
        self.key = key
        self.armed = False
        self.cut = False
        self.received: list[tuple[int, Any]] = []
        self.bad_data = 0

    def setup(self) -> None:
        self.end = mavlink_pipe.endpoint(PIPE, "autopilot")
        self.mav = mavlink.MAVLink(_PipeWriter(self.end), srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        if self.key:
            self.mav.signing.secret_key, self.mav.signing.sign_outgoing = signing_key(self.key), True
            self.mav.signing.link_id, self.mav.signing.timestamp = 0, 1
        self.end.set_receiver(self.input_queue(self._on_bytes, maxlen=4096))
        self.every(0.2, self.heartbeat)

    def heartbeat(self, now_ns: int = 0) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_HEXAROTOR, self.autopilot, base,
                                                    self.custom_mode, mavlink.MAV_STATE_STANDBY, 3))

    def send(self, msg: Any) -> None:
        if not self.cut:
            self.mav.send(msg)

    def _on_bytes(self, data: bytes) -> None:
        if self.cut:
            return
        for m in self.mav.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                self.bad_data += 1
                continue
            self.received.append((self.clock.now_ns(), m))
            kind = m.get_type()
            if kind == "COMMAND_LONG" and self.ack_result is not None:
                self._on_command(m)
            elif kind in ("PARAM_REQUEST_READ", "PARAM_SET") and m.param_id in self.params:
                if kind == "PARAM_SET":
                    self.params[m.param_id] = m.param_value
                self.send(mavlink.MAVLink_param_value_message(m.param_id.encode(), self.params[m.param_id],
                                                              mavlink.MAV_PARAM_TYPE_REAL32, len(self.params), 0))

    def _on_command(self, m: Any) -> None:
        if self.ack_result == mavlink.MAV_RESULT_ACCEPTED:
            if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and self.follow_arm:
                self.armed = m.param1 > 0.5
            elif m.command == mavlink.MAV_CMD_DO_SET_MODE and self.follow_modes:
                self.custom_mode = (px4_custom_mode(m.param2, m.param3) if self.personality == PX4
                                    else int(m.param2))
            elif m.command == mavlink.MAV_CMD_NAV_LAND and self.follow_modes:      # PX4 / ArduCopter: the land mode
                self.custom_mode = custom_mode(self.personality, "AUTO.LAND" if self.personality == PX4 else "LAND")
        self.send(mavlink.MAVLink_command_ack_message(m.command, self.ack_result, 0, 0, 0, 0))

    def messages(self, kind: str) -> list[tuple[int, Any]]:
        return [(t, m) for t, m in self.received if m.get_type() == kind]


class LockstepBridge:
    """The stack (bridge + peer), its fcu/status and command replies, and helpers."""

    def __init__(self, stack: LockstepStack, node: BridgeNode, peer: PeerNode) -> None:
        self.stack, self.node, self.peer = stack, node, peer
        self.status: list[VehicleStatus] = []
        stack.tap(VehicleStatus, self.status.append)
        self.setpoints = stack.bus.publisher(AttitudeSetpoint)
        self.frame_seq = 0
        self.producer_token: Any = None

    def now_ns(self) -> int:
        return self.stack.now_ns()

    def run_for(self, seconds: float) -> None:
        self.stack.run_for(seconds)

    def run_until(self, pred: Any, timeout_s: float) -> bool:
        """Run until ``pred()`` holds (True) or ``timeout_s`` of stack time passed (False)."""
        return self.stack.run_until(self.now_ns() + int(timeout_s * 1e9), pred) or bool(pred())

    def command(self, verb: str, argument: str = "", timeout_s: float = 5.0) -> CommandReply:
        """The bridge's reply, the stack run until it came (a test failure if it never does)."""
        reply = self.stack.command("bridge", verb, argument, timeout_s=timeout_s)
        assert reply is not None, f"no reply to {verb!r} within {timeout_s} s of stack time"
        return reply

    def put(self, roll: float, apply_at_ns: int, thrust_accel: float = 0.0, pitch: float = 0.0,
            frame_seq: int | None = None) -> AttitudeSetpoint:
        """Publish an MPC setpoint (frame_seq: the next one unless given)."""
        if frame_seq is None:
            self.frame_seq += 1
            frame_seq = self.frame_seq
        sp = AttitudeSetpoint(stamp_ns=max(0, apply_at_ns - 30 * MS), roll_rad=roll, pitch_rad=pitch,
                              thrust_accel_mps2=thrust_accel, apply_at_ns=apply_at_ns, frame_seq=frame_seq)
        self.setpoints.put(sp)
        return sp

    def last_status(self) -> VehicleStatus:
        return self.status[-1]


def fly(h: LockstepBridge, producer: bool = True) -> None:
    """Peer in OFFBOARD and armed, reported by a HEARTBEAT, the producer 'mpc' declared alive
    unless told (its token kept as ``h.producer_token``): the bridge then streams setpoints
    applied from now on (bridge/stream.py rule 2)."""
    if producer:
        h.producer_token = h.stack.bus.declare_alive("mpc")
    h.peer.custom_mode, h.peer.armed = custom_mode(h.peer.personality, OFFBOARD_MODE[h.peer.personality]), True
    h.peer.heartbeat()
    h.run_for(0.01)


@contextlib.contextmanager
def lockstep_bridge(cfg: BridgeConfig | None = None, start_s: float = 1.0, flying: bool = False,
                    **peer: Any) -> Iterator[LockstepBridge]:
    """Bridge and peer in one lockstep stack, run for ``start_s`` (discovery) before the test
    (then ``fly`` when flying)."""
    stack = LockstepStack(StackConfig(vehicle="bt", clock="lockstep"))
    node = BridgeNode(stack.stack, cfg or lockstep_config(), clock=stack.clock)
    p = PeerNode(stack.stack, stack.clock, **peer)
    stack.add("peer", p)
    stack.add("bridge", node)
    with stack:
        h = LockstepBridge(stack, node, p)
        h.run_for(start_s)
        if flying:
            fly(h)
        yield h
    assert stack.callback_errors() == {"peer": 0, "bridge": 0} and node.link.handler_errors == 0


def replace_failsafe(cfg: BridgeConfig, **kw: Any) -> BridgeConfig:
    return msgspec.structs.replace(cfg, failsafe=msgspec.structs.replace(cfg.failsafe, **kw))


@contextlib.contextmanager
def lockstep_sim_bridge(personality: str = "px4", cfg: BridgeConfig | None = None, sim_args: tuple[str, ...] = (),
                        start_s: float = 1.0, sim_config: str = "") -> Iterator[tuple[LockstepStack, Any, Any]]:
    """The sim node (services/sim, the autopilot end of the pipe) and the bridge in one
    lockstep stack, built from stack entries as `contractflight experiment` builds them
    (the sim's config: deploy/sim-experiment.toml unless ``sim_config`` is given)."""
    sim_cfg = sim_config or str(DEPLOY / "sim-experiment.toml")
    services = [ServiceSpec(name="sim", command="sim", config=sim_cfg,
                            args=["--personality", personality, "--no-camera", "--mavlink", f"inproc:{PIPE}",
                                  *sim_args]),
                ServiceSpec(name="bridge", command="bridge", args=["--url", f"inproc:{PIPE}"])]
    stack = LockstepStack(StackConfig(vehicle="bt", clock="lockstep", services=services),
                          configs={"bridge": cfg or lockstep_config()})
    with stack:
        stack.run_for(start_s)
        sim_node: Any = stack.nodes["sim"]
        bridge: Any = stack.nodes["bridge"]
        yield stack, sim_node.sim, bridge
    assert stack.callback_errors() == {"sim": 0, "bridge": 0} and bridge.link.handler_errors == 0
