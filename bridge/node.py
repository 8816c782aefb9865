"""The bridge node (adapter): control/setpoint in -> LET -> SET_ATTITUDE_TARGET out;
autopilot telemetry -> fcu/imu, fcu/attitude, fcu/range, fcu/status; failsafe on stale
setpoints or a dead critical service (DESIGN.md §1, §6). The cores do the work:
setpoint_map (U clamp, quaternion, thrust), let_scheduler (LET), failsafe, telemetry and
clock_offset (stamps), commands (COMMAND_ACK tracking). docs/bridge.md has the picture.

Threads: the MAVLink receive thread (bridge.link) and the liveliness watcher (Zenoh)
only push into the node's inbox; everything else runs on the node's one worker thread,
which sleeps until each setpoint's apply_at_ns (Node.at) and streams at stream_rate_hz.
"""
from __future__ import annotations

import msgspec

from bridge import commands as cmds
from bridge.clock_offset import ClockOffset
from bridge.config import BridgeConfig
from bridge.failsafe import REQUEST_SAFE_MODE, Failsafe
from bridge.let_scheduler import Applied, LetScheduler
from bridge.link import MavLink, mavlink
from bridge.modes import OFFBOARD_MODE
from bridge.setpoint_map import MavSetpoint, RejectedSetpoint, SetpointMapper
from bridge.telemetry import AutopilotState, TelemetryDecoder
from schemas.messages import (AttitudeSample, AttitudeSetpoint, Command, ImuSample, RangeSample,
                              VehicleStatus)
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.node import DEFERRED, Node

#: message types the receive thread hands to the worker (everything else is only counted)
WANTED = frozenset({"HEARTBEAT", "SYS_STATUS", "HIGHRES_IMU", "ATTITUDE_QUATERNION", "DISTANCE_SENSOR",
                    "COMMAND_ACK", "TIMESYNC", "STATUSTEXT", "PARAM_VALUE"})
GUID_OPTIONS_THRUST_BIT = 8
#: the autopilot parameter holding the hover thrust
HOVER_PARAM = {"px4": "MPC_THR_HOVER", "ardupilot": "MOT_THST_HOVER"}
MAV_QUEUE = 1024


class BridgeNode(Node):
    """MAVLink bridge to PX4/ArduPilot: setpoints out (LET), telemetry in, failsafe."""

    service = "bridge"
    config_type = BridgeConfig

    @classmethod
    def add_arguments(cls, parser) -> None:
        g = parser.add_argument_group("mavlink")
        g.add_argument("--url", help="MAVLink URL, overrides link.url (udpin:0.0.0.0:14540, "
                                     "tcp:127.0.0.1:5760, /dev/ttyACM0:921600)")
        g.add_argument("--signing-key-file", help="MAVLink 2 signing key file (64 hex chars)")

    # ---- wiring ---------------------------------------------------------------------------
    def setup(self) -> None:
        self.config = cfg = _with_overrides(self.config, self.args)
        self.sched = LetScheduler(cfg.queue_len)
        self.failsafe = Failsafe(cfg.failsafe)
        self.decoder = TelemetryDecoder(ClockOffset(cfg.telemetry.offset_window_s))
        self.ap = AutopilotState()
        self.tracker = cmds.CommandTracker(cfg.command_timeout_s, cfg.command_retries)
        self.mapper = SetpointMapper.for_autopilot(cfg.setpoint, "unknown")
        self.personality = ""
        self.sent_setpoints = 0
        self.mav_drops = 0
        self.last_text = ""
        self._t0_ns = self.clock.now_ns()
        self._stream_since_ns: int | None = None
        self._offboard_cmd: Command | None = None
        self._offboard_sent = False
        self._next_timesync_ns = 0
        self._fs_reason = ""
        self.pub_imu = self.publisher(ImuSample)
        self.pub_att = self.publisher(AttitudeSample)
        self.pub_range = self.publisher(RangeSample)
        self.pub_status = self.publisher(VehicleStatus)
        self.subscribe(AttitudeSetpoint, self.on_setpoint, maxlen=cfg.queue_len)   # FIFO
        self._mav_slot = self._inbox.slot(self.on_mavlink, MAV_QUEUE, self._count_mav_drop)
        self._live_slot = self._inbox.slot(self.on_liveliness, 64, self._count_mav_drop)
        self.link = MavLink(cfg.link, self._from_rx_thread, self.clock)
        self.link.start()
        self.watcher = LivelinessWatcher(self.bus.session, self.vehicle,
                                         lambda s, a: self._inbox.push(self._live_slot, (s, a)))
        self.every(1.0 / cfg.stream_rate_hz, self.stream_tick)
        self.every(cfg.status_period_s, self.publish_status)

    def teardown(self) -> None:
        self.watcher.close()
        self.link.close()

    def _from_rx_thread(self, m, arrival_ns: int) -> None:
        if m.get_type() in WANTED:
            self._inbox.push(self._mav_slot, (m, arrival_ns))

    def _count_mav_drop(self) -> None:
        self.mav_drops += 1

    # ---- setpoints: LET --------------------------------------------------------------------
    def on_setpoint(self, sp: AttitudeSetpoint) -> None:
        now = self.clock.now_ns()
        try:
            ms = self.mapper.map(sp.roll_rad, sp.pitch_rad, sp.thrust_accel_mps2, sp.yaw_rad)
        except RejectedSetpoint as e:
            self.health.error(f"setpoint {sp.seq} rejected: {e}")
            return
        self.failsafe.on_setpoint(now)
        applied = self.sched.offer(ms, sp.apply_at_ns, now)
        if applied is not None:
            self._apply(applied)
            if applied.late:
                self.ratelog.warning("late", "setpoint %d late by %.1f ms (contract violation)", sp.seq,
                                     (now - sp.apply_at_ns) / 1e6)
        elif self.sched.next_due_ns() is not None:
            self.at(sp.apply_at_ns, self.apply_due)

    def apply_due(self, now_ns: int) -> None:
        applied = self.sched.pop_due(self.clock.now_ns())
        if applied is not None:
            self._apply(applied)

    def _apply(self, applied: Applied) -> None:
        if not self.failsafe.active:
            self._send_setpoint(applied.value)

    def _send_setpoint(self, ms: MavSetpoint) -> None:
        ap = self.link.autopilot
        if ap is None:
            return
        now = self.clock.now_ns()
        if self._stream_since_ns is None:
            self._stream_since_ns = now
        boot_ms = ((now - self._t0_ns) // 1_000_000) & 0xFFFFFFFF
        msg = mavlink.MAVLink_set_attitude_target_message(boot_ms, ap.system_id, ap.component_id, ms.type_mask,
                                                          list(ms.q_wxyz), 0.0, 0.0, 0.0, ms.thrust)
        if self.link.send(msg):
            self.sent_setpoints += 1

    def stream_tick(self, now_ns: int) -> None:
        """50 Hz: failsafe, command retries, TIMESYNC, offboard entry, re-send the setpoint."""
        if self.failsafe.update(now_ns) == REQUEST_SAFE_MODE:
            self._request_safe_mode(now_ns)
        self._on_failsafe_change()
        self._send_commands(self.tracker.due(now_ns))
        self._timesync(now_ns)
        ms = self._stream_setpoint()
        if ms is not None:
            self._send_setpoint(ms)
        self._offboard_step(now_ns)

    def _stream_setpoint(self) -> MavSetpoint | None:
        yaw = self.sched.current.value.yaw_rad if self.sched.current is not None else 0.0
        if self.failsafe.active:
            return self.mapper.level_hover(yaw)
        if self.sched.current is not None:
            return self.sched.current.value
        if self._offboard_cmd is not None or self.ap.offboard:   # pre-stream before offboard
            return self.mapper.level_hover(yaw) if self.ap.armed else self.mapper.idle(yaw)
        return None

    # ---- failsafe ------------------------------------------------------------------------
    def on_liveliness(self, item: tuple[str, bool]) -> None:
        self.failsafe.on_liveliness(*item)
        self.failsafe.update(self.clock.now_ns())
        self._on_failsafe_change()

    def _on_failsafe_change(self) -> None:
        if self.failsafe.reason == self._fs_reason:
            return
        self._fs_reason = self.failsafe.reason
        self.health.flag("failsafe", self.failsafe.active)
        if self.failsafe.active:
            self.log.warning("FAILSAFE %s: level attitude, hover thrust", self.failsafe.reason)
            self.sched.clear()
            ms = self._stream_setpoint()
            if ms is not None:
                self._send_setpoint(ms)
        self.publish_status(self.clock.now_ns())

    def _request_safe_mode(self, now_ns: int) -> None:
        fs = self.config.failsafe
        if self.personality not in ("px4", "ardupilot"):
            self.last_text = "failsafe: autopilot unknown, no safe mode to ask for"
            return
        mode = fs.px4_safe_mode if self.personality == "px4" else fs.ardupilot_safe_mode
        self.last_text = f"failsafe {self.failsafe.reason}: requesting {mode}"
        self.log.warning("%s", self.last_text)
        self._command(cmds.set_mode_command(self.personality, mode), now_ns,
                      lambda ok, text: setattr(self, "last_text", f"failsafe safe mode: {text}"))
        self.publish_status(now_ns)

    # ---- commands ------------------------------------------------------------------------
    def on_command(self, cmd: Command):
        now = self.clock.now_ns()
        if cmd.verb == "reset_failsafe":
            ok, text = self.failsafe.reset(force=cmd.argument == "force")
            self._on_failsafe_change()
            return ok, text
        if cmd.verb not in ("arm", "disarm", "offboard", "land"):
            return None
        if self.link.autopilot is None:
            return False, "no autopilot discovered yet"
        if cmd.verb == "offboard":
            return self._start_offboard(cmd, now)
        mc = (cmds.land_command() if cmd.verb == "land"
              else cmds.arm_command(cmd.verb == "arm", force=cmd.argument == "force"))
        self._command(mc, now, lambda ok, text: self.reply(cmd, ok, text))
        return DEFERRED

    def _start_offboard(self, cmd: Command, now_ns: int):
        if self._offboard_cmd is not None:
            return False, "offboard entry already in progress"
        self._offboard_cmd, self._offboard_sent = cmd, False
        self._offboard_step(now_ns)
        return DEFERRED

    def _offboard_step(self, now_ns: int) -> None:
        """PX4: ask for OFFBOARD only after >= offboard_prestream_s of streamed setpoints."""
        cmd = self._offboard_cmd
        if cmd is None or self._offboard_sent or not self.personality:
            return
        if self.personality == "px4" and (self._stream_since_ns is None or now_ns - self._stream_since_ns
                                          < self.config.offboard_prestream_s * 1e9):
            return
        mode = OFFBOARD_MODE.get(self.personality)
        if mode is None:
            self._offboard_cmd = None
            self.reply(cmd, False, f"no offboard mode for autopilot {self.personality!r}")
            return

        def done(ok: bool, text: str) -> None:
            self._offboard_cmd = None
            self.reply(cmd, ok, text)

        self._offboard_sent = True
        self._command(cmds.set_mode_command(self.personality, mode), now_ns, done)

    def _command(self, mc: cmds.MavCommand, now_ns: int, done) -> None:
        self._send_commands(self.tracker.start(mc, now_ns, done))

    def _send_commands(self, pending: list[cmds.Pending]) -> None:
        ap = self.link.autopilot
        for p in pending:
            self.link.send(mavlink.MAVLink_command_long_message(ap.system_id, ap.component_id, p.cmd.command,
                                                                p.confirmation, *p.cmd.params))

    # ---- telemetry -----------------------------------------------------------------------
    def on_mavlink(self, item) -> None:
        m, arrival = item
        ap = self.link.autopilot
        if ap is None or m.get_srcSystem() != ap.system_id:
            return
        kind = m.get_type()
        if kind == "HEARTBEAT":
            if m.get_srcComponent() == ap.component_id:
                self.ap.on_heartbeat(m, arrival)
                if not self.personality:
                    self._on_discovered(arrival)
        elif kind == "HIGHRES_IMU":
            self._put(self.pub_imu, self.decoder.imu(m, arrival))
        elif kind == "ATTITUDE_QUATERNION":
            self._put(self.pub_att, self.decoder.attitude(m, arrival))
        elif kind == "DISTANCE_SENSOR":
            self._put(self.pub_range, self.decoder.range(m, arrival))
        elif kind == "SYS_STATUS":
            self.ap.on_sys_status(m)
        elif kind == "COMMAND_ACK":
            self._send_commands(self.tracker.on_ack(m.command, m.result, arrival))
        elif kind == "TIMESYNC":
            self.decoder.offset.timesync(int(m.tc1), int(m.ts1), arrival)
        elif kind == "STATUSTEXT":
            self.last_text = m.text
            self.log.info("autopilot: %s", m.text)
        elif kind == "PARAM_VALUE":
            self._on_param(m)

    @staticmethod
    def _put(pub, msg) -> None:
        if msg is not None:
            pub.put(msg)

    def _on_discovered(self, now_ns: int) -> None:
        self.personality = self.ap.personality
        self._remap(self.config.setpoint)
        t = self.config.telemetry
        for msg_id, hz in ((mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, t.imu_hz),
                           (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, t.attitude_hz),
                           (mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR, t.range_hz),
                           (mavlink.MAVLINK_MSG_ID_SYS_STATUS, t.sys_status_hz)):
            if hz > 0:
                self._command(cmds.message_interval_command(msg_id, hz), now_ns, self._log_result)
        sp = self.config.setpoint
        if self.personality == "ardupilot" and sp.ardupilot_set_guid_options:
            self._param_read("GUID_OPTIONS")
        if sp.hover_thrust_from_autopilot and self.personality in HOVER_PARAM:
            self._param_read(HOVER_PARAM[self.personality])
        self.publish_status(now_ns)

    def _remap(self, sp_cfg) -> None:
        """New mapper (personality or hover thrust changed); the counters carry over."""
        old = self.mapper
        self.config = msgspec.structs.replace(self.config, setpoint=sp_cfg)
        self.mapper = SetpointMapper.for_autopilot(sp_cfg, self.personality)
        self.mapper.rejected, self.mapper.clamped = old.rejected, old.clamped

    def _param_read(self, name: str) -> None:
        ap = self.link.autopilot
        self.link.send(mavlink.MAVLink_param_request_read_message(ap.system_id, ap.component_id,
                                                                  name.encode(), -1))

    def _log_result(self, ok: bool, text: str) -> None:
        (self.log.info if ok else self.log.warning)("%s", text)

    def _on_param(self, m) -> None:
        sp = self.config.setpoint
        if m.param_id == HOVER_PARAM.get(self.personality) and sp.hover_thrust_from_autopilot:
            if 0.05 < m.param_value < 0.95 and m.param_value != sp.hover_thrust:
                self.log.info("hover thrust %.3f from %s", m.param_value, m.param_id)
                self._remap(msgspec.structs.replace(sp, hover_thrust=float(m.param_value)))
            return
        if m.param_id != "GUID_OPTIONS" or not sp.ardupilot_set_guid_options:
            return
        value = int(m.param_value)
        want_thrust = self.config.setpoint.ardupilot_thrust == "thrust"
        want = value | GUID_OPTIONS_THRUST_BIT if want_thrust else value & ~GUID_OPTIONS_THRUST_BIT
        if want != value:
            ap = self.link.autopilot
            self.link.send(mavlink.MAVLink_param_set_message(ap.system_id, ap.component_id, b"GUID_OPTIONS",
                                                             float(want), mavlink.MAV_PARAM_TYPE_INT32))

    def _timesync(self, now_ns: int) -> None:
        period = self.config.telemetry.timesync_period_s
        if period <= 0 or self.link.autopilot is None or now_ns < self._next_timesync_ns:
            return
        self._next_timesync_ns = now_ns + int(period * 1e9)
        self.link.send(mavlink.MAVLink_timesync_message(0, self.clock.now_ns()))

    def publish_status(self, now_ns: int) -> None:
        connected = self.ap.connected(now_ns, self.config.link.connection_timeout_s)
        self.health.flag("autopilot_disconnected", not connected)
        ap = self.ap.personality if self.ap.personality in ("px4", "ardupilot") else "unknown"
        self.pub_status.put(VehicleStatus(
            stamp_ns=now_ns, connected=connected, armed=self.ap.armed, mode=self.ap.mode, autopilot=ap,
            offboard=self.ap.offboard, failsafe=self.failsafe.reason,
            setpoint_age_s=self.failsafe.setpoint_age_s(now_ns), late_setpoints=self.sched.late,
            rejected_setpoints=self.mapper.rejected, battery_v=self.ap.battery_v, message=self.last_text[:200]))


def _with_overrides(cfg: BridgeConfig, args) -> BridgeConfig:
    link = cfg.link
    if getattr(args, "url", None):
        link = msgspec.structs.replace(link, url=args.url)
    if getattr(args, "signing_key_file", None):
        link = msgspec.structs.replace(link, signing_key_file=args.signing_key_file)
    return msgspec.structs.replace(cfg, link=link)
