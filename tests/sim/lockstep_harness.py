"""Test harness: the sim node alone in a lockstep stack (services/runtime/lockstep.py), its
MAVLink endpoint on the in-process pipe ``inproc:<name>``, and on the pipe's companion end
a stock pymavlink MAVLink 2 parser in the role of the ground station / companion. Real
MAVLink bytes both ways; time is the stack's stepped clock only, so every timing the
tests assert is exact and independent of the machine's load."""
from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from schemas.frames import from_euler
from schemas.stack import ServiceSpec, StackConfig
from services.runtime import mavlink_pipe
from services.runtime.lockstep import LockstepStack
from services.sim.node import SimNode
from tests.sim.hover_client import hold_command

MS = 1_000_000
PIPE = "sim-test-fcu"


class Companion:
    """The companion end of the pipe: ``send`` packs a pymavlink message onto it; every
    message that comes back is kept as (stack time, message) in ``received``."""

    def __init__(self, stack: LockstepStack, signing_key: bytes | None = None) -> None:
        self.stack = stack
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.sign(signing_key)
        self.received: list[tuple[int, Any]] = []
        self.end = mavlink_pipe.endpoint(PIPE, "companion")
        self.end.set_receiver(self._on_bytes)

    def sign(self, key: bytes) -> None:
        s = self.mav.signing
        s.secret_key, s.link_id, s.sign_outgoing, s.timestamp = key, 0, True, 1

    def _on_bytes(self, data: bytes) -> None:
        for m in self.mav.parse_buffer(data) or []:
            self.received.append((self.stack.now_ns(), m))

    @property
    def sim(self):
        node: SimNode = self.stack.nodes["sim"]  # type: ignore[assignment]
        return node.sim

    @property
    def node(self) -> SimNode:
        return self.stack.nodes["sim"]  # type: ignore[return-value]

    def send(self, msg) -> None:
        self.end.send(msg.pack(self.mav))

    def send_bytes(self, data: bytes) -> None:
        self.end.send(data)

    def of(self, kind: str, since_ns: int = 0) -> list[tuple[int, Any]]:
        return [(t, m) for t, m in self.received if m.get_type() == kind and t >= since_ns]

    def latest(self, kind: str):
        for _, m in reversed(self.received):
            if m.get_type() == kind:
                return m
        return None

    def run_for(self, seconds: float) -> None:
        self.stack.run_for(seconds)

    def command(self, cmd: int, *params: float, timeout_s: float = 1.0):
        """COMMAND_LONG, then run the stack until its COMMAND_ACK (AssertionError if none)."""
        p = list(params) + [0.0] * (7 - len(params))
        n = len(self.received)
        self.send(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        self.stack.run_for(timeout_s, lambda: self._ack(cmd, n) is not None)
        ack = self._ack(cmd, n)
        assert ack is not None, f"no COMMAND_ACK for command {cmd}"
        return ack

    def _ack(self, cmd: int, start: int):
        for _, m in self.received[start:]:
            if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                return m
        return None

    def param(self, name: str) -> float:
        n = len(self.received)
        self.send(mavlink.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
        self.stack.run_for(0.1)
        for _, m in self.received[n:]:
            if m.get_type() == "PARAM_VALUE" and m.param_id == name:
                return m.param_value
        raise AssertionError(f"no PARAM_VALUE for {name}")

    def set_param(self, name: str, value: float) -> float:
        self.send(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32))
        return self.param(name)

    def attitude(self, roll: float, pitch: float, thrust: float, yaw: float = 0.0,
                 type_mask: int = 0b00000111) -> None:
        q = list(from_euler(roll, pitch, yaw))
        self.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, type_mask, q, 0.0, 0.0, 0.0, thrust))

    def hold(self, hover: float, target_d: float, seconds: float, ardupilot_climb: bool = False,
             period_s: float = 0.02) -> list[tuple[int, float]]:
        """Act as the companion for ``seconds`` of stack time: every period_s a
        SET_ATTITUDE_TARGET holding target_d (NED) from the newest LOCAL_POSITION_NED (PX4:
        thrust 0..1 around hover; ArduPilot default: 0.5 + climb-rate demand). (t, z) samples."""
        out = []
        for _ in range(int(round(seconds / period_s))):
            pos = self.latest("LOCAL_POSITION_NED")
            if pos is None:
                self.attitude(0.0, 0.0, 0.5 if ardupilot_climb else 0.0)
            else:
                r, pi, thr = hold_command((pos.x, pos.y, pos.z), (pos.vx, pos.vy, pos.vz),
                                          (0.0, 0.0, target_d), hover)
                if ardupilot_climb:  # climb demand [m/s] -> 0.5 + c/(2*2.5) (WPNAV_SPEED_UP 250 cm/s)
                    climb = max(-1.5, min(2.5, 1.5 * (pos.z - target_d)))
                    thr = 0.5 + climb / (2 * (2.5 if climb >= 0 else 1.5))
                self.attitude(r, pi, thr)
                out.append((self.stack.now_ns(), pos.z))
            self.stack.run_for(period_s)
        return out


def sim_stack(personality: str = "px4", *extra: str, camera: bool = False) -> LockstepStack:
    """A lockstep stack holding only the sim, its MAVLink on inproc:PIPE."""
    spec = ServiceSpec(name="sim", command="sim",
                       args=["--personality", personality, *([] if camera else ["--no-camera"]), "--seed", "1",
                             "--mavlink", f"inproc:{PIPE}", *extra])
    return LockstepStack(StackConfig(vehicle="t1", clock="lockstep", services=[spec]))


@contextlib.contextmanager
def lockstep_sim(personality: str = "px4", *extra: str, signing_key: bytes | None = None) -> Iterator[Companion]:
    """Yield a Companion on a started sim-only lockstep stack; closes it afterwards."""
    mavlink_pipe.reset()
    stack = sim_stack(personality, *extra)
    companion = Companion(stack, signing_key)
    stack.start()
    try:
        yield companion
    finally:
        stack.close()
