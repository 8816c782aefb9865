"""The bridge node (wiring): control/setpoint -> admission -> LET -> SET_ATTITUDE_TARGET;
autopilot telemetry -> fcu/imu, fcu/attitude, fcu/range, fcu/status; the failsafe on stale
setpoints or a dead critical service (DESIGN.md §1, §6). The cores (admission,
let_scheduler, stream, failsafe, commands, autopilot_session) decide; link.py speaks
MAVLink. All runs in the node's order (worker or lockstep executor): received messages
and liveliness changes come through input queues; a setpoint applies at its apply_at_ns
(Node.at). docs/bridge.md has the picture.
"""
from __future__ import annotations

from typing import Any

from bridge import commands as cmds
from bridge.admission import SetpointAdmission
from bridge.autopilot_session import WANTED, AutopilotSession
from bridge.config import BridgeConfig, add_link_arguments, with_overrides
from bridge.failsafe import REQUEST_SAFE_MODE, Failsafe
from bridge.let_scheduler import Applied, LetScheduler
from bridge.link import MavLink
from bridge.setpoint_map import RejectedSetpoint
from bridge.stream import SetpointStream, StreamInputs
from schemas.messages import AttitudeSample, AttitudeSetpoint, Command, ImuSample, RangeSample, VehicleStatus
from schemas.messages import VoEstimate
from schemas.topics import topic_for
from services.runtime.node import DEFERRED, Node


class BridgeNode(Node):
    """MAVLink bridge to PX4/ArduPilot: setpoints out (LET), telemetry in, failsafe."""

    service = "bridge"
    config_type = BridgeConfig

    @classmethod
    def add_arguments(cls, parser) -> None:
        add_link_arguments(parser)

    def setup(self) -> None:
        self.config = cfg = with_overrides(self.config, self.args)
        self.admission, self.sched = SetpointAdmission(cfg.admission), LetScheduler(cfg.queue_len)
        self.failsafe, self.stream = Failsafe(cfg.failsafe), SetpointStream(cfg.failsafe.level_hover_max_s)
        self.sent_setpoints, self._fs_reason = 0, ""
        self.pubs = {t: self.publisher(t) for t in (ImuSample, AttitudeSample, RangeSample, VehicleStatus)}
        self.subscribe(AttitudeSetpoint, self.on_setpoint, maxlen=cfg.queue_len)   # FIFO
        self.link = MavLink(cfg.link, self.on_mavlink, self.clock, WANTED)
        self.fcu = AutopilotSession(cfg, self.link, self.reply)
        if cfg.fcu_estimate.enabled:                        # the autopilot's EKF as a position source
            self.pubs[VoEstimate] = self.publisher(VoEstimate)
        if cfg.vision_out.enabled:                          # our estimate to the autopilot
            self.subscribe(topic_for(cfg.vision_out.topic), self.fcu.on_estimate, latest=True)
        self.link.start(self.input_queue)
        self.watch_liveliness(self.on_liveliness)
        self.every(1.0 / cfg.stream_rate_hz, self.stream_tick)
        self.every(cfg.status_period_s, self.publish_status)

    def teardown(self) -> None:
        self.link.close()

    def on_setpoint(self, sp: AttitudeSetpoint) -> None:
        now = self.clock.now_ns()
        why = self.admission.admit(sp.apply_at_ns, sp.frame_seq, now)
        try:
            ms = self.fcu.mapper.map(sp.roll_rad, sp.pitch_rad, sp.thrust_accel_mps2, sp.yaw_rad) if not why else None
        except RejectedSetpoint as e:
            ms, why = None, str(e)
        if ms is None:
            self.health.error(f"setpoint {sp.seq} dropped: {why}")
            return
        applied = self.sched.offer(ms, sp.apply_at_ns, now)
        if applied is not None:
            self._apply(applied)
        elif self.sched.next_due_ns() is not None:
            self.at(sp.apply_at_ns, lambda t: self._apply(self.sched.pop_due(t)))

    def _apply(self, applied: Applied | None) -> None:
        """A setpoint takes effect: the stale timer restarts; it goes out unless in failsafe."""
        if applied is None:
            return
        self.failsafe.on_setpoint(applied.applied_ns)
        if applied.late:
            self.ratelog.warning("late", "setpoint late by %.1f ms (contract violation)",
                                 (applied.applied_ns - applied.apply_at_ns) / 1e6)
        if not self.failsafe.active and self.link.send_attitude_target(applied.value, applied.applied_ns):
            self.sent_setpoints += 1
            self.stream.sent(applied.applied_ns)

    def stream_tick(self, now_ns: int) -> None:
        """stream_rate_hz: failsafe, the setpoint stream, the autopilot session's tick."""
        if self.failsafe.update(now_ns) == REQUEST_SAFE_MODE:
            self.fcu.request_safe_mode(self.failsafe.reason, now_ns)
        self._on_failsafe_change(now_ns)
        self._stream(now_ns)
        self.fcu.tick(now_ns, self.stream.since_ns)

    def _stream(self, now_ns: int) -> None:
        cur = self.sched.current
        ms = self.stream.tick(self.fcu.mapper, StreamInputs(
            current=cur.value if cur else None, failsafe_since_ns=self.failsafe.since_ns,
            attitude_mode=self.fcu.ap.offboard, entering=self.fcu.offboard.entering, armed=self.fcu.ap.armed,
            producer_alive=self.failsafe.producer_alive), now_ns)
        if ms is not None and self.link.send_attitude_target(ms, now_ns):
            self.sent_setpoints += 1

    def on_liveliness(self, service: str, alive: bool) -> None:
        if alive and service == self.config.failsafe.producer_service:
            self.admission.reset()                          # a (re)started producer: new frame_seq
        self.failsafe.on_liveliness(service, alive)
        self.failsafe.update(now := self.clock.now_ns())
        if self._on_failsafe_change(now):
            self._stream(now)                                # level hover at once, not at the next tick

    def _on_failsafe_change(self, now_ns: int) -> bool:
        """Act on a new failsafe state; True when a failsafe has just latched."""
        if self.failsafe.reason == self._fs_reason:
            return False
        self._fs_reason = self.failsafe.reason
        self.health.flag("failsafe", self.failsafe.active)
        if self.failsafe.active:
            self.log.warning("FAILSAFE %s: level attitude, hover thrust", self.failsafe.reason)
            self.sched.clear()
            self.fcu.cancel_offboard(f"failsafe {self.failsafe.reason}")
        self.publish_status(now_ns)
        return self.failsafe.active

    def on_command(self, cmd: Command) -> Any:
        if cmd.verb == "reset_failsafe":
            ok, text = self.failsafe.reset(force=cmd.argument == "force")
            if ok:
                self.sched.reset()
                self.admission.reset()
            self._on_failsafe_change(self.clock.now_ns())
            return ok, text
        if cmd.verb not in ("arm", "disarm", "offboard", "land"):
            return None
        why = cmds.refusal(cmd.verb, self.failsafe.reason, self.fcu.ap.armed, self.failsafe.producer_alive,
                           self.config.failsafe.producer_service)
        answer = (False, why) if why else self.fcu.verb(cmd, self.clock.now_ns(), self.stream.since_ns)
        return DEFERRED if answer is None else answer

    def on_mavlink(self, m: Any, arrival_ns: int) -> None:
        msg = self.fcu.on_message(m, arrival_ns)
        if msg is not None:
            self.pubs[type(msg)].put(msg)

    def publish_status(self, now_ns: int) -> None:
        ap = self.fcu.ap
        connected = ap.connected(now_ns, self.config.link.connection_timeout_s)
        self.health.flag("autopilot_disconnected", not connected)
        self.pubs[VehicleStatus].put(VehicleStatus(
            stamp_ns=now_ns, connected=connected, armed=ap.armed, mode=ap.mode, offboard=ap.offboard,
            autopilot=ap.personality, failsafe=self.failsafe.reason,
            setpoint_age_s=self.failsafe.setpoint_age_s(now_ns),
            late_setpoints=self.sched.late, rejected_setpoints=self.fcu.mapper.rejected + self.admission.dropped,
            battery_v=ap.battery_v, message=self.fcu.text[:200]))
