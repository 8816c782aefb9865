"""The bridge's conversation with the autopilot, setpoints aside (core: time passed in, no
bus; it talks through a bridge.link.MavLink).

On the autopilot's first HEARTBEAT (discovery): the personality picks the setpoint mapper,
SET_MESSAGE_INTERVAL asks for the telemetry rates, and the parameter sync starts
(bridge/param_sync.py: hover thrust, GUID_OPTIONS). Discovery runs again on every
reconnect: a new link epoch (TCP reconnect, re-lock), a HEARTBEAT back after
connection_timeout_s, or the autopilot's clock going back (a reboot). Then: telemetry messages become bus
messages (bridge/telemetry.py), COMMAND_ACKs resolve commands (bridge/commands.py), the
offboard entry runs (bridge/offboard.py), and the failsafe's safe-mode request goes out.
With ``fcu_estimate`` the autopilot's LOCAL_POSITION_NED / ODOMETRY becomes a VoEstimate
(bridge/fcu_estimate.py); with ``vision_out`` the stack's estimate goes to the autopilot as
ODOMETRY (bridge/vision_out.py, ``on_estimate``). A HEARTBEAT leaving the attitude mode for a
mode the bridge did not ask for (bridge/mode_watch.py: e.g. ArduCopter's boot-time reset to
STABILIZE) becomes the fcu/status note.
Deferred command answers go to ``reply(request, ok, text)``.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from bridge import commands as cmds
from bridge.clock_offset import ClockOffset
from bridge.config import BridgeConfig, SetpointConfig
from bridge.fcu_estimate import FcuEstimator
from bridge.link import MavLink, mavlink
from bridge.mode_watch import ModeWatch
from bridge.offboard import OffboardEntry, OffboardResult
from bridge.param_sync import ParamOut, ParamSync
from bridge.setpoint_map import SetpointMapper
from bridge.telemetry import AutopilotState, TelemetryDecoder
from bridge.vision_out import VisionOut
from schemas.mavlink_protocol import ATTITUDE_MODES
from schemas.messages import AttitudeSample, ImuSample, RangeSample, StateEstimate, VoEstimate

log = logging.getLogger(__name__)

Reply = Callable[[Any, bool, str], None]
#: message types the session handles (the link only counts the others)
WANTED = frozenset({"HEARTBEAT", "SYS_STATUS", "HIGHRES_IMU", "ATTITUDE_QUATERNION", "DISTANCE_SENSOR",
                    "COMMAND_ACK", "TIMESYNC", "STATUSTEXT", "PARAM_VALUE", "LOCAL_POSITION_NED", "ODOMETRY"})
#: the message id of each autopilot-estimate message (bridge/fcu_estimate.py)
ESTIMATE_MSG_ID = {"local_position_ned": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   "odometry": mavlink.MAVLINK_MSG_ID_ODOMETRY}
Telemetry = ImuSample | AttitudeSample | RangeSample | VoEstimate


class AutopilotSession:
    """See the module doc. ``mapper`` is the setpoint mapper for the autopilot as known now."""

    def __init__(self, cfg: BridgeConfig, link: MavLink, reply: Reply) -> None:
        self.cfg, self.link, self.reply = cfg, link, reply
        self.ap = AutopilotState()
        self.decoder = TelemetryDecoder(ClockOffset(cfg.telemetry.offset_window_s))
        self.tracker = cmds.CommandTracker(cfg.command_timeout_s, cfg.command_retries)
        self.offboard = OffboardEntry(cfg.offboard_prestream_s, cfg.offboard_confirm_timeout_s)
        self.mapper = SetpointMapper.for_autopilot(cfg.setpoint, "unknown")
        self.params: ParamSync | None = None
        self.personality = ""
        self.text = ""   # the latest autopilot STATUSTEXT or bridge note, for fcu/status
        self.rediscoveries = 0
        self._epoch = self._resets = 0
        self.streaming = False
        link.flying = self.stack_flies
        self.fcu_estimate = (FcuEstimator(cfg.fcu_estimate, self.decoder.stamp) if cfg.fcu_estimate.enabled
                             else None)
        self.vision = VisionOut(cfg.vision_out, mavlink) if cfg.vision_out.enabled else None
        self.attitude: AttitudeSample | None = None   # the autopilot's latest, for vision_out
        self.modes = ModeWatch()   # mode changes the bridge did not ask for
        self.now_ns = 0  # stack time of the call being served [ns]

    # ---- received ---------------------------------------------------------------------------
    def on_message(self, m: Any, arrival_ns: int) -> Telemetry | None:
        """Handle one message of the discovered autopilot; telemetry comes back for the bus."""
        self.now_ns = arrival_ns
        ap = self.link.autopilot
        if ap is None or m.get_srcSystem() != ap.system_id:
            return None
        kind = m.get_type()
        msg: Telemetry | None = self.decoder.decode(m, arrival_ns)
        if isinstance(msg, AttitudeSample):
            self.attitude = msg
        if msg is None and self.fcu_estimate is not None:
            msg = self.fcu_estimate.decode(m, arrival_ns)
        if msg is not None or kind in ("LOCAL_POSITION_NED", "ODOMETRY"):
            return msg
        if kind == "COMMAND_ACK":
            self._send_commands(self.tracker.on_ack(m.command, m.result, arrival_ns))
        elif kind == "PARAM_VALUE" and self.params is not None:
            self._send_params(self.params.on_value(m.param_id, m.param_value, arrival_ns))
        elif m.get_srcComponent() == ap.component_id:
            why = self._discovery_due(m, arrival_ns)
            old_mode = self.ap.mode
            self.ap.on_message(m, arrival_ns)
            if kind == "HEARTBEAT":
                self._check_mode(old_mode)
            if kind == "STATUSTEXT":
                self.text = self.ap.text
                log.info("autopilot: %s", self.ap.text)
            if why:
                self._on_discovered(arrival_ns, why)
        return None

    def _discovery_due(self, m: Any, arrival_ns: int) -> str:
        """Why discovery must run (again) at this message, or "": the first HEARTBEAT, a new
        link epoch (a reconnect or a re-lock), a HEARTBEAT back after connection_timeout_s,
        or an autopilot clock that went back (a reboot; bridge.clock_offset resets)."""
        if m.get_type() != "HEARTBEAT":
            return ""
        last = self.ap.last_heartbeat_ns
        if not self.personality:
            return "first HEARTBEAT"
        if self.link.epoch != self._epoch:
            return "new connection"
        if last is not None and arrival_ns - last > self.cfg.link.connection_timeout_s * 1e9:
            return f"HEARTBEAT back after {(arrival_ns - last) / 1e9:.1f} s"
        if self.decoder.offset.resets != self._resets:
            return "autopilot clock went back (reboot)"
        return ""

    def _on_discovered(self, now_ns: int, why: str) -> None:
        """Discovery: telemetry rates asked for, the parameter sync (hover thrust) started."""
        if self.personality:
            log.warning("autopilot rediscovery: %s: telemetry rates and parameters asked for again", why)
            self.rediscoveries += 1
        self._epoch, self._resets = self.link.epoch, self.decoder.offset.resets
        self.personality = self.ap.personality
        self._remap(self.cfg.setpoint)
        for mc in cmds.stream_rate_commands(self.cfg.telemetry):
            self.command(mc, now_ns, _log_result)
        fe = self.cfg.fcu_estimate
        if fe.enabled:
            self.command(cmds.message_interval_command(ESTIMATE_MSG_ID[fe.message], fe.rate_hz), now_ns, _log_result)
        self.params = ParamSync(self.cfg.setpoint, self.personality, self.cfg.command_timeout_s,
                                self.cfg.command_retries)
        self._send_params(self.params.start(now_ns))

    def _remap(self, sp_cfg: SetpointConfig) -> None:
        """New mapper (personality, hover thrust or thrust semantics changed); counters carry over."""
        old = self.mapper
        self.mapper = SetpointMapper.for_autopilot(sp_cfg, self.personality)
        self.mapper.rejected, self.mapper.clamped = old.rejected, old.clamped

    # ---- sent ----------------------------------------------------------------------------------
    def tick(self, now_ns: int, streaming_since_ns: int | None) -> None:
        """The stream timer: HEARTBEAT/TIMESYNC, command and parameter re-tries, offboard entry."""
        self.now_ns = now_ns
        self.streaming = streaming_since_ns is not None
        self.link.tick(now_ns, self.cfg.telemetry.timesync_period_s)
        self._send_commands(self.tracker.due(now_ns))
        if self.params is not None:
            self._send_params(self.params.due(now_ns))
        self._offboard(self.offboard.step(now_ns, streaming_since_ns, self.ap.mode), now_ns)

    def on_estimate(self, est: StateEstimate) -> None:
        """The companion's fused state to the autopilot (bridge/vision_out.py)."""
        if self.vision is None or self.link.autopilot is None:
            return
        q = self.attitude.q_wxyz if self.attitude is not None else None
        out = self.vision.build(est, q, self.personality)
        if out is not None:
            self.link.send(out)

    def stack_flies(self) -> bool:
        """The vehicle armed, in its attitude mode, or the bridge streaming setpoints (the
        ground-station rules, bridge/gcs_forward.py)."""
        return self.ap.armed or self.ap.offboard or self.streaming

    def command(self, mc: cmds.MavCommand | None, now_ns: int, done: Callable[[bool, str], None]) -> None:
        if mc is not None:
            if mc.label.startswith("mode ") or mc.label == "land":   # the mode the bridge asks for
                self.modes.requested(mc.label[5:] if mc.label != "land" else cmds.LAND_MODE.get(self.personality, ""))
            self._send_commands(self.tracker.start(mc, now_ns, done))

    def verb(self, request: Any, now_ns: int, streaming_since_ns: int | None) -> tuple[bool, str] | None:
        """arm / disarm [force] / land / offboard: sent; answered later through ``reply``
        (None), or at once when impossible (``(False, why)``)."""
        self.now_ns = now_ns
        if self.link.autopilot is None:
            return False, "no autopilot discovered yet"
        if request.verb == "offboard":
            self._offboard(self.offboard.start(request, self.personality), now_ns)
            self._offboard(self.offboard.step(now_ns, streaming_since_ns, self.ap.mode), now_ns)
            return None
        mc = (cmds.land_command() if request.verb == "land"
              else cmds.arm_command(request.verb == "arm", force=request.argument == "force"))
        self.command(mc, now_ns, lambda ok, text: self.reply(request, ok, text))
        return None

    def request_safe_mode(self, reason: str, now_ns: int, done: Callable[[bool, str], None] | None = None) -> None:
        """The failsafe's request for the autopilot's own safe mode (DESIGN.md §6 step 3);
        ``done(ok, text)`` when it is resolved (ACK or last timeout)."""
        mc = cmds.safe_mode_command(self.personality, self.cfg.failsafe)
        if mc is None:
            self.text = "failsafe: autopilot unknown, no safe mode to ask for"
            return
        self.text = f"failsafe {reason}: requesting {mc.label}"
        log.warning("%s", self.text)

        def answered(ok: bool, text: str) -> None:
            self.text = f"failsafe safe mode: {text}"
            if done is not None:
                done(ok, text)
        self.command(mc, now_ns, answered)

    def _check_mode(self, old: str) -> None:
        """A HEARTBEAT came: note a mode change out of the attitude mode the bridge did not ask for."""
        note = self.modes.on_mode(old, self.ap.mode, ATTITUDE_MODES.get(self.personality, frozenset()))
        if note:
            self.text = note
            log.warning("%s", note)

    def cancel_offboard(self, why: str) -> None:
        self._offboard(self.offboard.cancel(why), self.now_ns)

    def _offboard(self, out: cmds.MavCommand | OffboardResult | None, now_ns: int) -> None:
        if isinstance(out, OffboardResult):
            self.reply(out.request, out.ok, out.text)
        elif out is not None:
            self.command(out, now_ns, self._offboard_ack)

    def _offboard_ack(self, ok: bool, text: str) -> None:
        self._offboard(self.offboard.on_ack(ok, text, self.now_ns), self.now_ns)

    def _send_commands(self, pending: list[cmds.Pending]) -> None:
        for p in pending:
            self.link.send_command(p)

    def _send_params(self, out: list[ParamOut]) -> None:
        for p in out:
            self.link.send_param(p)
        if self.params is not None and self.params.setpoint_config() != self.mapper.cfg:
            self._remap(self.params.setpoint_config())


def _log_result(ok: bool, text: str) -> None:
    (log.info if ok else log.warning)("%s", text)
