"""The sim's Zenoh adapter: publishes GroundTruth on sim/truth, CameraFrame on sim/camera
(+ CameraInfo on sim/camera_info), and in lockstep ClockTick on clock; the vehicle's
other interface is its MAVLink endpoint (IMU, attitude, range go out as MAVLink).

Real-time clock: a RealTimeRunner thread paces the simulator; publishing happens in its
on_tick (publishers are thread-safe; nothing else touches the simulator). Lockstep: time
moves only on a ``step`` command (``cmd/sim``, value = seconds to advance): the worker
steps in control ticks, serving MAVLink between them, publishes, then a ClockTick.
"""
from __future__ import annotations

import threading
import time

import msgspec

from schemas.messages import CameraInfo, ClockTick, Command, GroundTruth
from schemas.topics import topic_for
from services.runtime.node import Node
from services.sim.assembly import build_endpoint, build_simulator
from services.sim.config import SimConfig
from services.sim.realtime import RealTimeRunner
from services.sim.sim_args import add_sim_arguments, apply_sim_arguments

LOCKSTEP_CHUNK_NS = 4_000_000
CAMERA_INFO_PERIOD_NS = 1_000_000_000


class SimNode(Node):
    """SITL hexrotor + autopilot (PX4/ArduPilot MAVLink) + downward camera."""

    service = "sim"
    config_type = SimConfig

    @classmethod
    def add_arguments(cls, parser) -> None:
        add_sim_arguments(parser)

    def setup(self) -> None:
        self.cfg = apply_sim_arguments(self.config, self.args)
        self.sim = build_simulator(self.cfg)
        self.endpoint = build_endpoint(self.cfg, self.sim)
        self.truth_pub = self.publisher(GroundTruth)
        self.cam_pub = self.publisher(topic_for("sim/camera"))
        self.info_pub = self.publisher(topic_for("sim/camera_info"))
        self.clock_pub = self.publisher(ClockTick)
        self._truth_ns = int(1e9 / self.cfg.truth_rate_hz)
        self._next_truth = self._next_info = 0
        self._runner = None
        # stamps go out on the stack clock (DESIGN.md §2): in real time the sim's own time
        # (which its MAVLink side reports as time since boot) plus the stack time at start
        self._stamp_offset_ns = self.clock.now_ns() - self.sim.now_ns if self.cfg.clock == "realtime" else 0
        if self.cfg.clock == "realtime":
            self._runner = RealTimeRunner(self.sim, self.endpoint, self.cfg.speed, on_tick=self._publish)
            self._runner_thread = threading.Thread(target=self._runner.run, args=(self.stop_event,),
                                                   name="sim-realtime", daemon=True)
            self._runner_thread.start()
        self.log.info("sim %s, clock %s, camera %s", self.cfg.personality, self.cfg.clock,
                      "on" if self.cfg.camera_enabled else "off")

    def _publish(self) -> None:
        sim = self.sim
        now = sim.now_ns
        off = self._stamp_offset_ns
        if now >= self._next_truth:
            self._next_truth = now + self._truth_ns
            truth = sim.truth()
            truth.stamp_ns += off
            self.truth_pub.put(truth)
        for frame in sim.drain_frames():
            frame.stamp_ns += off
            self.cam_pub.put(frame)
        if sim.camera is not None and now >= self._next_info:
            self._next_info = now + CAMERA_INFO_PERIOD_NS
            info: CameraInfo = msgspec.structs.replace(sim.camera_info(), stamp_ns=now + off)
            self.info_pub.put(info)
        sim.drain_imu()
        h = self.health
        h.flag("offboard_lost", sim.autopilot.failsafe == "offboard_lost")
        h.flag("guided_timeout", sim.autopilot.failsafe == "guided_timeout")

    def on_command(self, cmd: Command):
        if cmd.verb != "step":
            return None
        if self.cfg.clock != "lockstep":
            return False, "step needs clock = lockstep"
        if not (0.0 < cmd.value <= 60.0):
            return False, f"step value must be in (0, 60] s, got {cmd.value}"
        t0, wall0 = self.sim.now_ns, time.perf_counter()
        target = t0 + int(round(cmd.value * 1e9))
        while self.sim.now_ns < target:
            self.endpoint.poll()
            self.sim.step_to(min(target, self.sim.now_ns + LOCKSTEP_CHUNK_NS))
            self.endpoint.send_due()
            self._publish()
        wall = max(time.perf_counter() - wall0, 1e-9)
        self.clock_pub.put(ClockTick(stamp_ns=self.sim.now_ns, step_ns=self.sim.now_ns - t0,
                                     real_time_factor=(self.sim.now_ns - t0) / 1e9 / wall))
        return True, f"t_ns={self.sim.now_ns}"

    def teardown(self) -> None:
        self.stop_event.set()
        if getattr(self, "_runner", None) is not None:  # setup may have failed before it
            self._runner_thread.join(timeout=2.0)
        for link in self.endpoint.links if hasattr(self, "endpoint") else ():
            link.close()
