"""Autopilot commands (MAVLink command protocol), their COMMAND_ACK tracking, and the
operator verbs of ``cmd/bridge`` (core).

Each command goes out as COMMAND_LONG; the tracker waits ``timeout_s`` for the
COMMAND_ACK with the same command id, re-sends up to ``retries`` times with
``confirmation`` + 1 (as the protocol says), and calls ``done(ok, text)`` once: on
MAV_RESULT_ACCEPTED, on any other result, or on the last timeout. MAV_RESULT_IN_PROGRESS
keeps waiting. An ACK names only the command id, so commands with the same id go one at
a time: a second one waits in a queue until the first is resolved.

Operator verbs (sent on ``cmd/bridge``; ``Verbs`` answers them):

- arm / disarm [force]: MAV_CMD_COMPONENT_ARM_DISARM (force: param2 21196); answered when the
  HEARTBEAT reports the armed state.
- offboard: bridge/offboard.py (stream, DO_SET_MODE OFFBOARD / GUIDED_NOGPS); answered when
  the mode is reported.
- land: MAV_CMD_NAV_LAND; answered when the land mode (AUTO.LAND / LAND) is reported.
- hold: DO_SET_MODE px4_hold_mode / ardupilot_hold_mode (the autopilot holds, the stack's
  setpoints are no longer followed); answered when the mode is reported.
- takeoff [--value: climb time s] / start: relayed to the setpoint producer (the MPC: take-off
  to the reference's start height, then the reference from ``start``; a height argument is
  refused, the height is the trajectory's); answered with the producer's reply.
- reset_failsafe [force]: clears a latched failsafe; answered at once.
- level: MAV_CMD_PREFLIGHT_CALIBRATION with param5 = 2 (board level: the autopilot takes the
  present attitude as level, e.g. ArduPilot's AHRS_TRIM_X/Y), the first-flight step that
  removes a tilt offset of the accelerometers; disarmed only, on level ground; answered on the ACK.

The report is what counts, never the ACK alone (a mode set during ArduPilot's boot was
ACKed, then reset to STABILIZE 1.5 s later). ``refusal`` says which verbs the bridge
refuses in the present state. Also here: the SET_MESSAGE_INTERVAL and safe-mode commands.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import msgspec
from pymavlink.dialects.v20 import ardupilotmega as mav

from bridge.config import BridgeConfig, FailsafeConfig, TelemetryConfig
from schemas.mavlink_protocol import ARDUPILOT, PX4, set_mode_params
from schemas.messages import Command, CommandReply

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


def level_command() -> MavCommand:
    """MAV_CMD_PREFLIGHT_CALIBRATION, param5 = 2: board level (the other params 0: no gyro,
    compass, baro or radio calibration)."""
    return _cmd(mav.MAV_CMD_PREFLIGHT_CALIBRATION, "level", 0, 0, 0, 0, 2)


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


#: verbs relayed to the setpoint producer (the MPC node has them)
RELAYED = ("takeoff", "start")
#: verbs whose MAVLink command the bridge sends and whose outcome it waits for
REPORTED = ("arm", "disarm", "land", "hold")
#: verbs answered on the autopilot's COMMAND_ACK alone (nothing to see in the HEARTBEAT)
ACKED = ("level",)
#: the land mode each autopilot reports after MAV_CMD_NAV_LAND
LAND_MODE = {PX4: "AUTO.LAND", ARDUPILOT: "LAND"}


class VerbFacts(msgspec.Struct, frozen=True, kw_only=True):
    """The state the refusals decide on. blocked: the pre-flight check's failure ("")."""

    personality: str
    failsafe: str
    armed: bool
    attitude_mode: bool
    producer_alive: bool
    producer: str
    blocked: str = ""


def refusal(verb: str, f: VerbFacts) -> str:
    """Why the bridge refuses a verb now ("" = go ahead): nothing before discovery; no arming,
    offboard entry, take-off or start while a failsafe is latched or a pre-flight check
    fails; no offboard entry of an armed vehicle whose setpoint producer is not alive (it
    would get thrust nobody controls); take-off and start only armed, in the attitude mode,
    with the producer alive; level only disarmed. land, hold and disarm are never refused once
    discovered."""
    if f.personality not in (PX4, ARDUPILOT) and verb in (*REPORTED, *ACKED, "offboard", *RELAYED):
        return f"no autopilot discovered yet (is {f.personality or 'none'!r})"
    if verb in ("arm", "offboard", *RELAYED) and f.failsafe:
        return f"{verb} refused: failsafe {f.failsafe} latched (reset_failsafe first)"
    if verb in ("arm", "offboard", *RELAYED) and f.blocked:
        return f"{verb} refused: {f.blocked}"
    if verb in ACKED and f.armed:
        return f"{verb} refused: armed (level the vehicle on the ground, disarmed)"
    if verb == "offboard" and f.armed and not f.producer_alive:
        return f"offboard refused: armed and the setpoint producer {f.producer!r} is not alive"
    if verb in RELAYED and not (f.armed and f.attitude_mode and f.producer_alive):
        return (f"{verb} refused: needs the vehicle armed (is {f.armed}), in its offboard mode (is {f.attitude_mode}) "
                f"and the producer {f.producer!r} alive (is {f.producer_alive})")
    return ""


def verb_command(cmd: Command, personality: str, cfg: BridgeConfig) -> tuple[MavCommand, str]:
    """The MAVLink command of a REPORTED verb and the outcome to wait for ("armed",
    "disarmed" or "mode:<name>")."""
    if cmd.verb in ("arm", "disarm"):
        return arm_command(cmd.verb == "arm", force=cmd.argument == "force"), cmd.verb + "ed"
    if cmd.verb == "land":
        return land_command(), f"mode:{LAND_MODE.get(personality, '')}"
    mode = cfg.px4_hold_mode if personality == PX4 else cfg.ardupilot_hold_mode
    return set_mode_command(personality, mode), f"mode:{mode}"


class _Awaited(msgspec.Struct, kw_only=True):
    request: Any
    want: str
    deadline_ns: int
    text: str


#: ``Verbs.handle``: the answer comes later through ``reply``
LATER = "later"


class Verbs:
    """The operator verbs (module doc): ``handle`` refuses or starts one; REPORTED verbs are
    answered when the HEARTBEAT reports their outcome (``on_ack``, then ``step`` on every
    stream tick); RELAYED verbs go to the producer (``forward``, ``on_relay_reply``). Every
    later answer goes to ``reply(request, ok, text)``. ``fcu`` is the AutopilotSession
    (``command``, ``verb``), ``relay(Command)`` publishes on the producer's cmd topic."""

    def __init__(self, cfg: BridgeConfig, fcu: Any, relay: Callable[[Command], None],
                 reply: Callable[[Any, bool, str], None]) -> None:
        self.cfg, self.fcu, self.relay, self.reply = cfg, fcu, relay, reply
        self.confirm_ns = int(cfg.offboard_confirm_timeout_s * 1e9)
        self.relay_ns = int(cfg.command_timeout_s * (cfg.command_retries + 1) * 1e9)
        self.producer = cfg.failsafe.producer_service
        self.awaited: list[_Awaited] = []
        self.relayed: dict[int, _Awaited] = {}
        self._n = 0

    def handle(self, cmd: Command, failsafe: Any, blocked: str, now_ns: int, streaming_since_ns: int | None
               ) -> tuple[bool, str] | str | None:
        """(False, why) refused; LATER (answered through ``reply``); None: not a verb of ours.
        failsafe: the bridge.failsafe.Failsafe; blocked: the pre-flight check's failure."""
        if cmd.verb == "reset_failsafe":
            return failsafe.reset(force=cmd.argument == "force")
        if cmd.verb == "takeoff" and cmd.argument:
            return False, ("takeoff refused: it climbs to the reference's start (the MPC's trajectory, "
                           "deploy/mpc.toml), not to a given height; --value is the climb time [s]")
        ap = self.fcu.ap
        facts = VerbFacts(personality=self.fcu.personality, failsafe=failsafe.reason, armed=ap.armed,
                          attitude_mode=ap.offboard, producer_alive=failsafe.producer_alive, producer=self.producer,
                          blocked=blocked)
        why = refusal(cmd.verb, facts)
        if why:
            return False, why
        if cmd.verb in RELAYED:
            self.relay(self.forward(cmd, now_ns))
        elif cmd.verb in REPORTED:
            mc, want = verb_command(cmd, facts.personality, self.cfg)
            self.fcu.command(mc, now_ns, lambda ok, text: self.on_ack(cmd, want, ok, text, self.fcu.now_ns))
        elif cmd.verb in ACKED:
            self.fcu.command(level_command(), now_ns, lambda ok, text: self.reply(cmd, ok, text))
        elif cmd.verb == "offboard":
            answer = self.fcu.verb(cmd, now_ns, streaming_since_ns)
            return LATER if answer is None else answer
        else:
            return None
        return LATER

    def on_ack(self, request: Any, want: str, ok: bool, text: str, now_ns: int) -> None:
        if not ok:
            self.reply(request, False, text)
        else:
            self.awaited.append(_Awaited(request=request, want=want, deadline_ns=now_ns + self.confirm_ns, text=text))

    def step(self, now_ns: int, armed: bool, mode: str) -> None:
        """Answer what the autopilot now reports, or what timed out."""
        reported = {"armed": armed, "disarmed": not armed}
        for a in list(self.awaited):
            seen = reported.get(a.want, a.want == f"mode:{mode}")
            if seen or now_ns >= a.deadline_ns:
                self.awaited.remove(a)
                what = a.want.removeprefix("mode:")
                self.reply(a.request, seen, f"{a.text}; {what} reported" if seen else
                           f"{a.text}, but the autopilot still reports {'armed' if armed else 'disarmed'}, "
                           f"mode {mode or 'none'} ({what} expected)")
        for rid, r in list(self.relayed.items()):
            if now_ns >= r.deadline_ns:
                del self.relayed[rid]
                self.reply(r.request, False, f"{r.request.verb}: no reply from {self.producer}")

    def forward(self, cmd: Command, now_ns: int) -> Command:
        """The Command to send to the producer for ``cmd`` (a fresh request id)."""
        self._n += 1
        rid = now_ns + self._n
        self.relayed[rid] = _Awaited(request=cmd, want="", deadline_ns=now_ns + self.relay_ns, text="")
        return Command(stamp_ns=now_ns, target=self.producer, verb=cmd.verb, request_id=rid,
                       argument=cmd.argument, value=cmd.value)

    def on_relay_reply(self, r: CommandReply) -> None:
        pending = self.relayed.pop(r.request_id, None)
        if pending is not None:
            self.reply(pending.request, r.ok, f"{self.producer}: {r.message}")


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
