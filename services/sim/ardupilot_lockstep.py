"""ArduPilot SITL in lockstep with our physics, a pure core (no socket): each servo packet
of the firmware steps the Simulator one firmware frame and yields the JSON state to answer
(ardupilot_json.py has the packet formats and the motor map).

The lockstep rule (SIM_JSON.cpp recv_fdm): ArduPilot sends its servos, then blocks until
a state arrives, and advances its own clock by the difference of our timestamps. So:
- a new frame (frame_count above the last): hold its motor commands, step the physics by
  1 / frame_rate (SIM_RATE_HZ), sample the IMU and answer;
- the same frame_count again (ArduPilot resends after 1 s without an answer): answer the
  last state again, without stepping;
- a lower frame_count: the firmware restarted. Our world goes on (a vehicle whose
  flight controller reboots keeps its state); the firmware's time restarts, so timestamps
  are sent from a new epoch (this instant = 0 s), which keeps them its time since boot.
"""
from __future__ import annotations

import logging
from typing import Annotated

import msgspec
from msgspec import Meta

from services.runtime.ratelog import RateLimitedLog
from services.sim.ardupilot_json import (
    ARDUCOPTER_HEXA_X_MOTOR,
    ServoPacket,
    motor_commands,
    parse_servo_packet,
    state_line,
)
from services.sim.simulator import Simulator

log = logging.getLogger(__name__)
_rlog = RateLimitedLog(log, 5.0)


class ArduPilotJsonConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The JSON interface of ``contractflight sim --backend ardupilot-json``.

    port: UDP port we listen on for servo packets, ArduPilot's --sim-port-out (its default
    9002 + 10 x instance: 9032 for -I3) [port]. pwm_min_us / pwm_max_us: the ESC's range,
    ArduPilot's MOT_PWM_MIN / MOT_PWM_MAX [us]. motor_of_rotor: ArduPilot motor (SERVOn)
    driving each of our six rotors (ardupilot_json.py: hexa X). min_rate_hz / max_rate_hz:
    bounds on the frame rate the firmware asks for (a step is 1 / rate) [Hz].
    rangefinder: send rng_1 (RNGFND1_TYPE = 100 reads it): our range finder's reading before
    its own valid-range gate, so ArduPilot's driver applies RNGFND1_MIN / _MAX (on the ground
    it reads "out of range low", not "no data", as a real sensor; NaN only for no return).
    """

    port: Annotated[int, Meta(ge=0, le=65535)] = 9032
    pwm_min_us: float = 1000.0
    pwm_max_us: float = 2000.0
    motor_of_rotor: tuple[int, int, int, int, int, int] = ARDUCOPTER_HEXA_X_MOTOR
    min_rate_hz: Annotated[float, Meta(gt=0.0)] = 50.0
    max_rate_hz: Annotated[float, Meta(gt=0.0)] = 10000.0
    rangefinder: bool = True


class JsonLockstep:
    """``on_input(datagram) -> reply or None`` (firmware_links.LockstepCore; ArduPilot paces
    itself, so nothing happens between its frames); counters: frames, resends, restarts,
    rejected, skipped."""

    def __init__(self, sim: Simulator, cfg: ArduPilotJsonConfig | None = None) -> None:
        self.sim, self.cfg = sim, cfg or ArduPilotJsonConfig()
        self.last_count: int | None = None
        self.epoch_ns = 0
        self.last_reply: bytes | None = None
        self.frames = self.resends = self.restarts = self.rejected = self.skipped = 0

    def on_connect(self) -> None:   # UDP: a restart shows in frame_count instead
        return None

    def on_disconnect(self) -> None:
        return None

    def on_idle(self, now_s: float) -> None:
        return None

    def wake_in_s(self, now_s: float) -> None:
        return None

    def counters(self) -> str:
        return (f"{self.frames} frames, {self.resends} resends, {self.restarts} restarts, {self.skipped} skipped, "
                f"{self.rejected} rejected")

    def on_input(self, data: bytes) -> bytes | None:
        """The state to send back for one datagram of the firmware (None: not a servo packet)."""
        pkt = parse_servo_packet(data)
        if pkt is None:
            self.rejected += 1
            _rlog.warning("junk", "not an ArduPilot servo packet (%d bytes; %d so far)", len(data), self.rejected)
            return None
        return self.on_packet(pkt)

    def on_packet(self, pkt: ServoPacket) -> bytes:
        last = self.last_count
        if last is not None and pkt.frame_count == last and self.last_reply is not None:
            self.resends += 1
            return self.last_reply
        c, sim = self.cfg, self.sim
        new_run = last is None or pkt.frame_count < last
        if new_run:   # the firmware's first frame: its time 0 is now
            if last is not None:
                self.restarts += 1
                log.warning("ArduPilot restarted (frame %d after %d): its clock restarts at 0 s", pkt.frame_count, last)
            self.epoch_ns = sim.now_ns
        elif last is not None and pkt.frame_count > last + 1:
            self.skipped += pkt.frame_count - last - 1
        self.last_count = pkt.frame_count
        sim.set_motor_commands(motor_commands(pkt.pwm_us, c.pwm_min_us, c.pwm_max_us, c.motor_of_rotor))
        if not new_run:
            rate = min(max(float(pkt.frame_rate_hz), c.min_rate_hz), c.max_rate_hz)
            sim.step_to(sim.now_ns + int(round(1e9 / rate)))
        self.frames += 1
        return self._reply()

    def _reply(self) -> bytes:
        sim = self.sim
        imu = sim.sample_imu()
        range_m = sim.range_model.last_ungated_m if self.cfg.rangefinder else None
        self.last_reply = state_line((sim.now_ns - self.epoch_ns) * 1e-9, sim.state(), imu, range_m)
        return self.last_reply
