"""The bridge node (wiring): control/setpoint -> admission -> LET -> SET_ATTITUDE_TARGET;
autopilot telemetry -> fcu/*; the failsafe (DESIGN.md §1, §6). The cores decide, link.py
speaks MAVLink; all runs in the node's order (worker or lockstep executor): received
messages and liveliness changes come through input queues, a setpoint applies at its
apply_at_ns (Node.at). docs/bridge.md has the picture."""
from __future__ import annotations

from typing import Any

from bridge import commands as cmds
from bridge.admission import SetpointAdmission
from bridge.autopilot_session import WANTED, AutopilotSession
from bridge.brake import Brake
from bridge.config import BridgeConfig, add_link_arguments, with_overrides
from bridge.failsafe import REQUEST_SAFE_MODE, Failsafe, FcuFacts
from bridge.fcu_status import vehicle_status
from bridge.learning import InFlightLearning
from bridge.let_scheduler import Applied, LetScheduler
from bridge.link import MavLink
from bridge.stream import SETPOINT, SetpointStream, StreamInputs
from schemas import messages as msgs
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
        self.brake, self.learner = Brake(cfg.failsafe, cfg.setpoint.gravity_mps2), InFlightLearning(cfg.setpoint)
        self._fs_reason = ""
        kinds = (msgs.ImuSample, msgs.AttitudeSample, msgs.RangeSample, msgs.VehicleStatus)
        self.pubs: dict[type, Any] = {t: self.publisher(t) for t in kinds}
        self.subscribe(msgs.AttitudeSetpoint, self.on_setpoint, maxlen=cfg.queue_len)   # FIFO
        self.subscribe(msgs.StateEstimate, self.on_estimate)
        self.link = MavLink(cfg.link, self.on_mavlink, self.clock, WANTED)
        self.fcu = AutopilotSession(cfg, self.link, self.reply)
        if cfg.fcu_estimate.enabled:                        # the autopilot's EKF as a position source
            self.pubs[msgs.VoEstimate] = self.publisher(msgs.VoEstimate)
        if cfg.vision_out.enabled:                          # our estimate to the autopilot
            self.subscribe(topic_for(cfg.vision_out.topic), self.fcu.on_estimate, latest=True)
        self.verbs = cmds.Verbs(cfg, self.fcu, self.publisher(msgs.Command, service=cfg.failsafe.producer_service).put,
                                self.reply)
        self.subscribe(msgs.CommandReply, self.verbs.on_relay_reply, service=cfg.failsafe.producer_service)
        self.link.start(self.input_queue)
        self.watch_liveliness(self.on_liveliness)
        self.every(1.0 / cfg.stream_rate_hz, self.stream_tick)
        self.every(cfg.status_period_s, self.publish_status)

    def teardown(self) -> None:
        self.link.close()

    def on_estimate(self, est: msgs.StateEstimate) -> None:
        """One subscription for both readers (one decode and one callback per estimate: it
        reaches the bridge just before the setpoint computed from it)."""
        self.brake.on_estimate(est)
        self.learner.on_estimate(est)

    def on_setpoint(self, sp: msgs.AttitudeSetpoint) -> None:
        now = self.clock.now_ns()
        why = self.admission.admit(sp.apply_at_ns, sp.frame_seq, now)
        ms, why = (None, why) if why else self.fcu.mapper.checked(sp)
        if ms is None:
            self.health.error(f"setpoint {sp.seq} dropped: {why}")
            return
        applied = self.sched.offer(ms, sp.apply_at_ns, now)
        if applied is not None:
            self._apply(applied)
        elif self.sched.next_due_ns() is not None:
            self.at(sp.apply_at_ns, lambda t: self._apply(self.sched.pop_due(t)))

    def _apply(self, applied: Applied | None) -> None:
        """A setpoint takes effect: the stale timer restarts; the stream rule says what goes out."""
        if applied is None:
            return
        self.failsafe.on_setpoint(applied.applied_ns)
        if applied.late:
            self.ratelog.warning("late", "setpoint late by %.1f ms (contract violation)",
                                 (applied.applied_ns - applied.apply_at_ns) / 1e6)
        self._stream(applied.applied_ns)

    def stream_tick(self, now_ns: int) -> None:
        """stream_rate_hz: failsafe, the setpoint stream, verbs awaiting reports, the session's tick."""
        self._failsafe_step(now_ns)
        self._stream(now_ns)
        self.verbs.step(now_ns, self.fcu.ap.armed, self.fcu.ap.mode)
        self.fcu.tick(now_ns, self.stream.since_ns)

    def _stream(self, now_ns: int) -> None:
        cur, ap, mapper = self.sched.current, self.fcu.ap, self.fcu.mapper
        mapper.hover_scale, mapper.trim_accel_ne = self.learner.hover.scale, self.learner.trim.accel_ne_mps2
        s = StreamInputs(current=cur, failsafe_since_ns=self.failsafe.since_ns, attitude_mode=ap.offboard,
                         entering=self.fcu.offboard.entering, armed=ap.armed,
                         producer_alive=self.failsafe.producer_alive, blocked=self._blocked(),
                         brake_rp=self.brake.tilt(now_ns, self.failsafe.since_ns, cur.value.yaw_rad if cur else 0.0))
        ms = self.stream.tick(mapper, s, now_ns)
        if ms is not None and self.link.send_attitude_target(ms, now_ns):
            self.learner.commanded(now_ns, ms if self.stream.kind == SETPOINT else None)

    def _blocked(self) -> str:
        return self.fcu.params.blocked if self.fcu.params is not None else ""

    def _failsafe_step(self, now_ns: int) -> bool:
        """Update the failsafe and act on it; True when a failsafe has just latched."""
        facts = FcuFacts.of(self.fcu.ap, self.fcu.personality, now_ns, self.config.link.connection_timeout_s)
        if self.failsafe.update(now_ns, facts) == REQUEST_SAFE_MODE:
            self.fcu.request_safe_mode(self.failsafe.reason, now_ns, self.failsafe.on_safe_mode_answer)
        if self.failsafe.reason == self._fs_reason:
            return False
        self._fs_reason = self.failsafe.reason
        self.health.flag("failsafe", self.failsafe.active)
        if self.failsafe.active:
            self.log.warning("FAILSAFE %s: level attitude, hover thrust, brake", self.failsafe.reason)
            self.sched.clear()
            self.fcu.cancel_offboard(f"failsafe {self.failsafe.reason}")
        else:                                               # cleared: the old setpoint never comes back,
            self.sched.reset()                              # and the producer's frames start afresh
            self.admission.reset()
        self.publish_status(now_ns)
        return self.failsafe.active

    def on_liveliness(self, service: str, alive: bool) -> None:
        if alive and service == self.config.failsafe.producer_service:
            self.admission.reset()                          # a (re)started producer: new frame_seq
        self.failsafe.on_liveliness(service, alive)
        if self._failsafe_step(now := self.clock.now_ns()):
            self._stream(now)                                # level hover at once, not at the next tick

    def on_command(self, cmd: msgs.Command) -> Any:
        now = self.clock.now_ns()
        answer = self.verbs.handle(cmd, self.failsafe, self._blocked(), now, self.stream.since_ns)
        self._failsafe_step(now)                            # a reset_failsafe acts at once
        return DEFERRED if answer == cmds.LATER else answer

    def on_mavlink(self, m: Any, arrival_ns: int) -> None:
        msg = self.fcu.on_message(m, arrival_ns)
        if msg is not None:
            self.pubs[type(msg)].put(msg)

    def publish_status(self, now_ns: int) -> None:
        connected, blocked = self.fcu.ap.connected(now_ns, self.config.link.connection_timeout_s), self._blocked()
        self.health.flag("autopilot_disconnected", not connected)
        self.health.flag("preflight_blocked", bool(blocked))
        self.pubs[msgs.VehicleStatus].put(vehicle_status(now_ns, connected, self.fcu, self.failsafe, self.sched,
                                                    self.admission, blocked))
