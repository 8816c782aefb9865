"""PX4 SITL in lockstep with our physics, a pure core (no socket; the wall clock injected):
the simulator side of PX4's simulator_mavlink (px4_hil.py has the messages).

PX4's lockstep rule: its clock is the time_usec of HIL_SENSOR id 0, and each sensor frame
lets its estimator and controllers run once and answer with HIL_ACTUATOR_CONTROLS. So,
as gazebo-classic's mavlink_interface does it:
- on a (re)connection the firmware's time restarts: frames count from a new epoch, the
  first one at one sensor period;
- until the first HIL_ACTUATOR_CONTROLS (PX4 booting) frames go out paced at ``speed``
  (sim s per wall s) so that PX4's time moves;
- from then on each frame waits for the answer to the previous one (the motors it holds
  for the next period), then for its wall instant (pacing): step the physics one sensor
  period, send HIL_SENSOR (+ HIL_GPS, DISTANCE_SENSOR when due). An answer that does not
  come within reply_timeout_s of wall time is counted (unanswered) and the frame goes
  anyway, so a stalled firmware never freezes the world.

``frame_log_path`` records, per HIL_SENSOR frame, PX4's time_usec and the injected wall
clock's instant just before the frame is handed to the socket [ns]: in lockstep that
instant is when PX4's clock reads time_usec (its sensor sample time), the truth against
which the bridge's autopilot-to-stack stamp mapping is measured (tests/autopilot).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Annotated

import msgspec
from msgspec import Meta
from pymavlink.dialects.v20 import ardupilotmega as mav  # common is its subset: one dialect loaded

from services.sim.px4_hil import HilHome, distance_sensor, field_ned_gauss, hil_gps, hil_sensor, motor_commands
from services.sim.simulator import Simulator

log = logging.getLogger(__name__)

#: a simulator's MAVLink identity (gazebo-classic's mavlink_interface default)
SIM_SYSTEM, SIM_COMPONENT = 1, 51
#: UTC at the world's t = 0 [us] (HIL_GPS time_usec; 2026-01-01T00:00:00Z)
UTC_EPOCH_US = 1_767_225_600_000_000


class Px4HilConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The simulator port of ``contractflight sim --backend px4-hil``.

    port: TCP port we listen on; PX4 instance N connects to 4560 + N [port].
    sensor_rate_hz: HIL_SENSOR rate = PX4's lockstep rate (IMU_INTEG_RATE 250 in SITL) [Hz].
    gps_rate_hz / range_rate_hz: HIL_GPS / DISTANCE_SENSOR rates [Hz].
    speed: pacing (sim s per wall s). reply_timeout_s: wall time a frame waits for PX4's
    answer before it goes anyway [s]. max_lag_s: behind the wall by more than this, pacing
    restarts from now instead of racing [s]. home: origin and magnetic field (px4_hil.py).
    frame_log_path: CSV file "connection,time_usec,sent_ns" per frame ("" = none; module doc).
    """

    port: Annotated[int, Meta(ge=0, le=65535)] = 4563
    sensor_rate_hz: Annotated[float, Meta(gt=0.0, le=2000.0)] = 250.0
    gps_rate_hz: Annotated[float, Meta(gt=0.0, le=50.0)] = 10.0
    range_rate_hz: Annotated[float, Meta(gt=0.0, le=100.0)] = 20.0
    speed: Annotated[float, Meta(gt=0.0, le=100.0)] = 1.0
    reply_timeout_s: Annotated[float, Meta(gt=0.0)] = 0.5
    max_lag_s: Annotated[float, Meta(gt=0.0)] = 0.25
    home: HilHome = msgspec.field(default_factory=HilHome)
    frame_log_path: str = ""


class FrameLog:
    """The frame record of ``frame_log_path`` (module doc), flushed every ``flush_every`` frames."""

    def __init__(self, path: str, flush_every: int = 250) -> None:
        self._f = open(path, "w", encoding="ascii")
        self._f.write("connection,time_usec,sent_ns\n")
        self._flush_every, self._n = flush_every, 0

    def write(self, connection: int, time_us: int, sent_ns: int) -> None:
        self._f.write(f"{connection},{time_us},{sent_ns}\n")
        self._n += 1
        if self._n % self._flush_every == 0:
            self._f.flush()

    def flush(self) -> None:
        self._f.flush()


class HilLockstep:
    """on_connect / on_input(bytes) / on_idle(wall_s) -> bytes to send; wake_in_s(wall_s)."""

    def __init__(self, sim: Simulator, cfg: Px4HilConfig | None = None,
                 wall_s: Callable[[], float] = time.monotonic) -> None:
        self.sim, self.cfg, self.wall_s = sim, cfg or Px4HilConfig(), wall_s
        self._mav = mav.MAVLink(None, srcSystem=SIM_SYSTEM, srcComponent=SIM_COMPONENT)
        self._step_ns = int(round(1e9 / self.cfg.sensor_rate_hz))
        self._gps_ns = int(round(1e9 / self.cfg.gps_rate_hz))
        self._range_ns = int(round(1e9 / self.cfg.range_rate_hz))
        self._field = field_ned_gauss(self.cfg.home)
        self.connected = False
        self.frames = self.answers = self.unanswered = self.connections = self.slips = 0
        self.lockstepped = False   # PX4 has answered once: frames wait for its answers
        self.frame_log = FrameLog(self.cfg.frame_log_path) if self.cfg.frame_log_path else None

    # -- the firmware's side ----------------------------------------------------------------
    def on_connect(self) -> bytes:
        """A (re)connected firmware: new epoch, parser and pacing; its first frame."""
        self.connections += 1
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        self.epoch_ns = self.sim.now_ns - self._step_ns
        self._next_gps = self._next_range = self.sim.now_ns
        self.connected, self.lockstepped, self._answered = True, False, False
        self._anchor(self.wall_s())
        return self._frame(step=False)

    def on_input(self, data: bytes) -> bytes | None:
        """Bytes from PX4: each HIL_ACTUATOR_CONTROLS sets the motors; a frame goes at once
        if this answer was what it waited for and its wall instant has come."""
        for msg in self._parser.parse_buffer(data) or []:
            if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                self.sim.set_motor_commands(motor_commands(msg))
                self.answers += 1
                self._answered = self.lockstepped = True
        return self.on_idle(self.wall_s())

    def on_idle(self, now_s: float) -> bytes | None:
        """The next frame if it is due now (answered or timed out, and paced), else None."""
        if not self.connected or self.wake_in_s(now_s) != 0.0:
            return None
        if self.lockstepped and not self._answered:
            self.unanswered += 1
        if now_s - self._due_s() > self.cfg.max_lag_s:
            self.slips += 1
            self._anchor(now_s)
        return self._frame(step=True)

    def wake_in_s(self, now_s: float) -> float | None:
        """Wall seconds until the next frame may go (0: now), None: waiting for PX4 only."""
        if not self.connected:
            return None
        wait = max(0.0, self._due_s() - now_s)
        if self.lockstepped and not self._answered:
            return max(wait, self._sent_s + self.cfg.reply_timeout_s - now_s, 0.0)
        return wait

    def counters(self) -> str:
        return (f"{self.frames} frames, {self.answers} answers, {self.unanswered} unanswered, {self.slips} slips, "
                f"{self.connections} connections")

    def on_disconnect(self) -> None:
        self.connected = False
        if self.frame_log is not None:
            self.frame_log.flush()

    # -- frames -------------------------------------------------------------------------------
    def _anchor(self, now_s: float) -> None:
        self._wall0, self._sim0 = now_s, self.sim.now_ns

    def _due_s(self) -> float:
        """Wall instant of the next frame: its sim time at ``speed`` from the anchor."""
        return self._wall0 + (self.sim.now_ns + self._step_ns - self._sim0) * 1e-9 / self.cfg.speed

    def _frame(self, step: bool) -> bytes:
        sim = self.sim
        if step:
            sim.step_to(sim.now_ns + self._step_ns)
        self._answered = False
        self._sent_s = self.wall_s()
        self.frames += 1
        state, imu = sim.state(), sim.sample_imu()
        t_us = (sim.now_ns - self.epoch_ns) // 1000
        out = [hil_sensor(t_us, state, imu.accel_mps2, imu.gyro_radps, self.cfg.home, self._field)]
        if sim.now_ns >= self._next_gps:
            self._next_gps = _next_instant(self._next_gps, self._gps_ns, sim.now_ns)
            out.append(hil_gps(t_us, UTC_EPOCH_US + sim.now_ns // 1000, state, self.cfg.home))
        rng = sim.range()
        if rng is not None and sim.now_ns >= self._next_range:
            self._next_range = _next_instant(self._next_range, self._range_ns, sim.now_ns)
            out.append(distance_sensor(t_us // 1000, rng.distance_m, rng.min_m, rng.max_m))
        data = b"".join(self._pack(m) for m in out)
        if self.frame_log is not None:   # packed: the socket gets it next
            self.frame_log.write(self.connections, t_us, int(round(self.wall_s() * 1e9)))
        return data

    def _pack(self, msg) -> bytes:
        data = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        return data


def _next_instant(due_ns: int, period_ns: int, now_ns: int) -> int:
    """The next instant of a periodic message on its cadence; after a gap, one period from now."""
    due_ns += period_ns
    return due_ns if due_ns > now_ns else now_ns + period_ns
