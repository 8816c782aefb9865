"""Autopilot commands (MAVLink command protocol) and their COMMAND_ACK tracking (core).

Each command goes out as COMMAND_LONG; the tracker waits ``timeout_s`` for the
COMMAND_ACK with the same command id, re-sends up to ``retries`` times with
``confirmation`` + 1 (as the protocol says), and calls ``done(ok, text)`` once: on
MAV_RESULT_ACCEPTED, on any other result, or on the last timeout. MAV_RESULT_IN_PROGRESS
keeps waiting. An ACK names only the command id, so commands with the same id go one at
a time: a second one waits in a queue until the first is resolved.

Verbs (the bridge node's command verbs, sent on ``cmd/bridge``):
arm, disarm (argument "force": MAV_CMD_COMPONENT_ARM_DISARM param2 = 21196), offboard
(PX4: stream setpoints >= offboard_prestream_s first, then MAV_CMD_DO_SET_MODE OFFBOARD;
ArduPilot: DO_SET_MODE GUIDED_NOGPS), land (MAV_CMD_NAV_LAND), reset_failsafe.
"""
from __future__ import annotations

from typing import Callable

import msgspec
from pymavlink.dialects.v20 import ardupilotmega as mav

from bridge.modes import set_mode_params

FORCE_ARM_DISARM_MAGIC = 21196.0


class MavCommand(msgspec.Struct, kw_only=True):
    """A COMMAND_LONG to send: command id, its 7 params, and a label for replies."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    label: str


def _cmd(command: int, label: str, *params: float) -> MavCommand:
    p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
    return MavCommand(command=command, params=p, label=label)


def arm_command(arm: bool, force: bool = False) -> MavCommand:
    return _cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, "arm" if arm else "disarm", 1.0 if arm else 0.0,
                FORCE_ARM_DISARM_MAGIC if force else 0.0)


def set_mode_command(personality: str, mode: str) -> MavCommand:
    """MAV_CMD_DO_SET_MODE for a named mode (bridge.modes); KeyError if unknown."""
    return _cmd(mav.MAV_CMD_DO_SET_MODE, f"mode {mode}", *set_mode_params(personality, mode))


def land_command() -> MavCommand:
    return _cmd(mav.MAV_CMD_NAV_LAND, "land")


def message_interval_command(msg_id: int, rate_hz: float) -> MavCommand:
    """MAV_CMD_SET_MESSAGE_INTERVAL: param2 = interval [us]."""
    return _cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, f"interval {msg_id}", msg_id, 1e6 / rate_hz)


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
