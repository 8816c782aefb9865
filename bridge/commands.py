"""Autopilot commands (MAVLink command protocol) and their COMMAND_ACK tracking (core).

Each command goes out as COMMAND_LONG; the tracker waits ``timeout_s`` for the
COMMAND_ACK with the same command id, re-sends up to ``retries`` times with
``confirmation`` + 1 (as the protocol says), and calls ``done(ok, text)`` once: on
MAV_RESULT_ACCEPTED, on any other result, or on the last timeout. MAV_RESULT_IN_PROGRESS
keeps waiting. An ACK names only the command id, so commands with the same id go one at
a time: a second one waits in a queue until the first is resolved.

Verbs (the bridge node's command verbs, sent on ``cmd/bridge``):
arm, disarm (argument "force": MAV_CMD_COMPONENT_ARM_DISARM param2 = 21196), offboard
(bridge/offboard.py: PX4 streams setpoints >= offboard_prestream_s first, then
MAV_CMD_DO_SET_MODE OFFBOARD; ArduPilot: DO_SET_MODE GUIDED_NOGPS; answered when the
HEARTBEAT reports the mode), land (MAV_CMD_NAV_LAND), reset_failsafe. ``refusal`` says
which the bridge refuses in the present state. Also here: the SET_MESSAGE_INTERVAL and
safe-mode commands.
"""
from __future__ import annotations

from collections.abc import Callable

import msgspec
from pymavlink.dialects.v20 import ardupilotmega as mav

from bridge.config import FailsafeConfig, TelemetryConfig
from schemas.mavlink_protocol import ARDUPILOT, PX4, set_mode_params

FORCE_ARM_DISARM_MAGIC = 21196.0


class MavCommand(msgspec.Struct, kw_only=True):
    """A COMMAND_LONG to send: command id, its 7 params, and a label for replies."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    label: str


def _cmd(command: int, label: str, *params: float) -> MavCommand:
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    return MavCommand(command=command, params=(p[0], p[1], p[2], p[3], p[4], p[5], p[6]), label=label)


def arm_command(arm: bool, force: bool = False) -> MavCommand:
    return _cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, "arm" if arm else "disarm", 1.0 if arm else 0.0,
                FORCE_ARM_DISARM_MAGIC if force else 0.0)


def set_mode_command(personality: str, mode: str) -> MavCommand:
    """MAV_CMD_DO_SET_MODE for a named mode (schemas.mavlink_protocol); KeyError if unknown."""
    return _cmd(mav.MAV_CMD_DO_SET_MODE, f"mode {mode}", *set_mode_params(personality, mode))


def land_command() -> MavCommand:
    return _cmd(mav.MAV_CMD_NAV_LAND, "land")


def message_interval_command(msg_id: int, rate_hz: float) -> MavCommand:
    """MAV_CMD_SET_MESSAGE_INTERVAL: param2 = interval [us]."""
    return _cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, f"interval {msg_id}", msg_id, 1e6 / rate_hz)


def stream_rate_commands(t: TelemetryConfig) -> list[MavCommand]:
    """The SET_MESSAGE_INTERVAL commands asking for the telemetry the bridge publishes."""
    rates = ((mav.MAVLINK_MSG_ID_HIGHRES_IMU, t.imu_hz), (mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, t.attitude_hz),
             (mav.MAVLINK_MSG_ID_DISTANCE_SENSOR, t.range_hz), (mav.MAVLINK_MSG_ID_SYS_STATUS, t.sys_status_hz))
    return [message_interval_command(msg_id, hz) for msg_id, hz in rates if hz > 0]


def safe_mode_command(personality: str, fs: FailsafeConfig) -> MavCommand | None:
    """DO_SET_MODE to the configured safe mode of this autopilot; None when it is unknown."""
    if personality == PX4:
        return set_mode_command(PX4, fs.px4_safe_mode)
    if personality == ARDUPILOT:
        return set_mode_command(ARDUPILOT, fs.ardupilot_safe_mode)
    return None


def refusal(verb: str, failsafe: str, armed: bool, producer_alive: bool, producer: str) -> str:
    """Why the bridge refuses a verb now ("" = go ahead): no arming and no offboard entry
    while a failsafe is latched; no offboard entry of an armed vehicle whose setpoint
    producer is not alive (it would get thrust nobody controls)."""
    if verb in ("arm", "offboard") and failsafe:
        return f"{verb} refused: failsafe {failsafe} latched (reset_failsafe first)"
    if verb == "offboard" and armed and not producer_alive:
        return f"offboard refused: armed and the setpoint producer {producer!r} is not alive"
    return ""


def result_name(result: int) -> str:
    e = mav.enums["MAV_RESULT"].get(int(result))
    return e.name if e is not None else f"MAV_RESULT {result}"


class Pending(msgspec.Struct, kw_only=True):
    """One command awaiting its ACK. deadline_ns: when the current try times out."""

    cmd: MavCommand
    done: Callable[[bool, str], None] | None
    deadline_ns: int
    confirmation: int = 0


class CommandTracker:
    """See the module doc. ``start``, ``on_ack`` and ``due`` return the commands the
    caller must send now (with their ``confirmation``)."""

    def __init__(self, timeout_s: float = 1.0, retries: int = 2) -> None:
        self.timeout_ns = int(timeout_s * 1e9)
        self.retries = retries
        self.pending: dict[int, Pending] = {}
        self.queued: dict[int, list[Pending]] = {}
        self.timeouts = 0

    def start(self, cmd: MavCommand, now_ns: int, done: Callable[[bool, str], None] | None = None) -> list[Pending]:
        p = Pending(cmd=cmd, done=done, deadline_ns=now_ns + self.timeout_ns)
        if cmd.command in self.pending:
            self.queued.setdefault(cmd.command, []).append(p)
            return []
        self.pending[cmd.command] = p
        return [p]

    def _finish(self, command: int, ok: bool, text: str, now_ns: int) -> list[Pending]:
        p = self.pending.pop(command)
        if p.done is not None:
            p.done(ok, text)
        waiting = self.queued.get(command)
        if not waiting:
            return []
        nxt = waiting.pop(0)
        nxt.deadline_ns = now_ns + self.timeout_ns
        self.pending[command] = nxt
        return [nxt]

    def on_ack(self, command: int, result: int, now_ns: int) -> list[Pending]:
        """Resolve the pending command with this id (an unexpected ACK is ignored)."""
        p = self.pending.get(int(command))
        if p is None:
            return []
        if int(result) == mav.MAV_RESULT_IN_PROGRESS:
            p.deadline_ns = now_ns + self.timeout_ns
            return []
        ok = int(result) == mav.MAV_RESULT_ACCEPTED
        return self._finish(int(command), ok, f"{p.cmd.label}: {result_name(result)}", now_ns)

    def due(self, now_ns: int) -> list[Pending]:
        """Re-sends of timed-out tries, and the queued commands that follow a last timeout."""
        out = []
        for command, p in list(self.pending.items()):
            if now_ns < p.deadline_ns:
                continue
            if p.confirmation >= self.retries:
                self.timeouts += 1
                out += self._finish(command, False, f"{p.cmd.label}: no COMMAND_ACK after "
                                    f"{p.confirmation + 1} tries", now_ns)
                continue
            p.confirmation += 1
            p.deadline_ns = now_ns + self.timeout_ns
            out.append(p)
        return out
