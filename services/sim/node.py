"""The sim's node adapter: publishes GroundTruth on sim/truth, CameraFrame on sim/camera
(+ CameraInfo on sim/camera_info); the vehicle's other interface is its MAVLink endpoint
(IMU, attitude, range go out as MAVLink).

Three ways to run, one publishing path (``_publish``):
- in a lockstep stack (``self.lockstep``, stack clock "lockstep"): no thread. The node
  advances the physics with one executor timer at a time, chained to its own next event
  instant (telemetry due on a MAVLink peer, truth publication, camera exposure), and
  before handling any MAVLink bytes (in-process links, ``--mavlink inproc:NAME``) it steps
  the physics to the current stack time, so a setpoint the bridge sends at apply_at acts
  from exactly then;
- real time (config clock "realtime"): a RealTimeRunner thread paces the simulator over
  UDP/TCP and publishes in its on_tick (publishers are thread-safe; nothing else touches
  the simulator);
- clock master over Zenoh (config clock "lockstep" in a process): time moves only on a
  ``step`` command (``cmd/sim``, value = seconds), published as a ClockTick;
- firmware in the loop (config backend "ardupilot-json" / "px4-hil"): real firmware is the
  autopilot and the clock. A thread serves its socket (firmware_links.serve); each of its
  frames steps the physics (the lockstep core) and publishes; stamps are the stack time
  at which the state was computed (the world runs at the firmware's pace).
"""
from __future__ import annotations

import threading
import time

import msgspec

from schemas.messages import ClockTick, Command, GroundTruth
from schemas.topics import topic_for
from services.runtime.node import Node
from services.sim.assembly import build_endpoint, build_firmware_link, build_simulator, start_firmware
from services.sim.config import SimConfig
from services.sim.firmware_loop import FirmwareLoop
from services.sim.mavlink_endpoint import MavlinkEndpoint
from services.sim.realtime import RealTimeRunner
from services.sim.sim_args import add_sim_arguments, apply_sim_arguments

STEP_CHUNK_NS = 4_000_000
CAMERA_INFO_PERIOD_NS = 1_000_000_000
#: MAVLink byte chunks queued for the lockstep handler before the oldest is dropped
MAVLINK_QUEUE = 4096


class SimNode(Node):
    """SITL hexrotor + autopilot (PX4/ArduPilot MAVLink) + downward camera."""

    service = "sim"
    config_type = SimConfig
    # set before setup runs: teardown works whatever failed
    endpoint: MavlinkEndpoint | None = None
    _runner_thread: threading.Thread | None = None
    firmware_loop: FirmwareLoop | None = None
    firmware_process = None
    _firmware_down_logged = False

    @classmethod
    def add_arguments(cls, parser) -> None:
        add_sim_arguments(parser)

    def setup(self) -> None:
        self._runner: RealTimeRunner | None = None
        self._event_ns: int | None = None     # the one chained lockstep event pending
        self.cfg = apply_sim_arguments(self.config, self.args)
        self.sim = build_simulator(self.cfg)
        if self.cfg.backend != "builtin":
            self._start_firmware_loop()
            return
        self.endpoint = self.ep = build_endpoint(self.cfg, self.sim)
        self._publishers()
        # stamps go out on the stack clock (DESIGN.md §2): the sim's own time (which its
        # MAVLink side reports as time since boot) plus the stack time at start
        realtime = not self.lockstep and self.cfg.clock == "realtime"
        self._stamp_offset_ns = self.clock.now_ns() - self.sim.now_ns if realtime or self.lockstep else 0
        if self.lockstep:
            self._start_lockstep()
        elif realtime:
            self._runner = RealTimeRunner(self.sim, self.endpoint, self.cfg.speed, on_tick=self._publish)
            self._runner_thread = threading.Thread(target=self._runner.run, args=(self.stop_event,),
                                                   name="sim-realtime", daemon=True)
            self._runner_thread.start()
        else:
            self.clock_pub = self.publisher(ClockTick)
        self.log.info("sim %s, %s, camera %s", self.cfg.personality,
                      "lockstep stack" if self.lockstep else f"clock {self.cfg.clock}",
                      "on" if self.cfg.camera_enabled else "off")

    # -- firmware in the loop ------------------------------------------------------------------
    def _start_firmware_loop(self) -> None:
        if self.lockstep:
            raise ValueError(f"backend {self.cfg.backend} runs real firmware in real time, not in a lockstep stack")
        self._publishers()
        server, core = build_firmware_link(self.cfg, self.sim)
        self.firmware_loop = FirmwareLoop(server, core, self._publish_firmware_frame)
        self.firmware_loop.start(lambda: start_firmware(self.cfg, server, self.sim.vehicle))
        self.firmware_process = self.firmware_loop.process
        self.every(1.0, self._check_firmware)
        self.log.info("sim physics for %s firmware, camera %s", self.cfg.backend,
                      "on" if self.cfg.camera_enabled else "off")

    def _reboot_firmware(self) -> tuple[bool, str]:
        """``cmd sim firmware_reboot``: the firmware process ends and starts again (a flight
        controller reboot; the world goes on). Done on its own thread: ending takes seconds."""
        fw = self.firmware_process
        if fw is None:
            return False, "no firmware started by this sim (backend builtin or --firmware not given)"
        old = fw.pid
        threading.Thread(target=fw.reboot, name="firmware-reboot", daemon=True).start()
        return True, f"rebooting firmware pid {old}"

    def _check_firmware(self, _now_ns: int) -> None:
        fw = self.firmware_process
        down = fw is not None and not fw.alive()
        if down and not self._firmware_down_logged and fw is not None:
            self.log.error("firmware exited (code %s); its last output:\n%s", fw.proc.returncode, fw.log_tail())
        self._firmware_down_logged = down
        self.health.flag("firmware_down", down)

    def _publish_firmware_frame(self) -> None:
        self._stamp_offset_ns = self.clock.now_ns() - self.sim.now_ns
        self._publish()

    # -- lockstep stack ---------------------------------------------------------------------
    def _publishers(self) -> None:
        self.truth_pub = self.publisher(GroundTruth)
        self.cam_pub = self.publisher(topic_for("sim/camera"))
        self.info_pub = self.publisher(topic_for("sim/camera_info"))
        self._truth_ns = int(1e9 / self.cfg.truth_rate_hz)
        self._next_truth = self._next_info = 0

    def _start_lockstep(self) -> None:
        links = self.ep.links
        if any(link.kind != "inproc" for link in links):
            raise ValueError("a lockstep stack needs in-process MAVLink links: --mavlink inproc:NAME")
        if not links:
            self.log.warning("lockstep without a MAVLink link: truth and camera only")
        for link in links:
            link.set_receiver(self.input_queue(self._mavlink_handler(link), maxlen=MAVLINK_QUEUE,
                                               on_drop=self._count_mavlink_drop))
        self._schedule(self.clock.now_ns())

    def _mavlink_handler(self, link):
        def on_mavlink(data: bytes) -> None:
            self._advance(self.clock.now_ns())
            self.ep.handle_bytes(link, link.peer, data)
            self._schedule(self._next_event_ns())   # e.g. SET_MESSAGE_INTERVAL made a stream due sooner
        return on_mavlink

    def _count_mavlink_drop(self) -> None:
        self.stats.counter("mavlink", "in").drops += 1

    def _advance(self, now_ns: int) -> None:
        """Physics to the stack time now (never backwards)."""
        self.sim.step_to(now_ns - self._stamp_offset_ns)

    def _on_event(self, now_ns: int) -> None:
        if now_ns != self._event_ns:   # superseded by an earlier event that rescheduled
            return
        self._event_ns = None
        self._advance(now_ns)
        self.ep.send_due()
        self._publish()
        self._schedule(self._next_event_ns())

    def _next_event_ns(self) -> int:
        """Stack time of the next telemetry send, truth publication or camera exposure, rounded
        up to the physics grid (as an autopilot sends on its loop's ticks): observing then
        never splits a physics step; only a MAVLink message arriving off the grid does."""
        sim = self.sim
        t = self._next_truth
        due = self.ep.next_due_ns()
        if due is not None and due < t:
            t = due
        cam = sim.next_exposure_ns()
        if cam is not None and cam < t:
            t = cam
        grid = sim.physics_step_ns
        t = -(-max(t, sim.now_ns) // grid) * grid
        return t + self._stamp_offset_ns

    def _schedule(self, t_ns: int) -> None:
        if self._event_ns is not None and self._event_ns <= t_ns:
            return
        self._event_ns = t_ns
        self.at(t_ns, self._on_event)

    # -- publishing (every mode) ---------------------------------------------------------------
    def _publish(self) -> None:
        sim = self.sim
        now = sim.now_ns
        off = self._stamp_offset_ns
        if now >= self._next_truth:
            self._next_truth += self._truth_ns
            if self._next_truth <= now:    # behind (real time on a loaded machine): no burst
                self._next_truth = now + self._truth_ns
            truth = sim.truth()
            truth.stamp_ns += off
            self.truth_pub.put(truth)
        for frame in sim.drain_frames():
            frame.stamp_ns += off
            self.cam_pub.put(frame)
        if now >= self._next_info and (info := sim.camera_info()) is not None:
            self._next_info = now + CAMERA_INFO_PERIOD_NS
            self.info_pub.put(msgspec.structs.replace(info, stamp_ns=now + off))
        sim.drain_imu()
        h = self.health
        if self.endpoint is None:   # firmware in the loop: its own failsafes, seen on its MAVLink
            loop = self.firmware_loop
            h.flag("firmware_frame_errors", loop is not None and loop.server.errors > 0)
            return
        h.flag("offboard_lost", sim.autopilot.failsafe == "offboard_lost")
        h.flag("guided_timeout", sim.autopilot.failsafe == "guided_timeout")
        h.flag("mavlink_handler_errors", self.ep.handler_errors > 0)

    # -- clock master over Zenoh ------------------------------------------------------------------
    def on_command(self, cmd: Command):
        if cmd.verb == "firmware_reboot":
            return self._reboot_firmware()
        if cmd.verb != "step":
            return None
        if self.lockstep or self.cfg.clock != "lockstep":
            return False, "step needs a sim process with clock = lockstep (a lockstep stack steps itself)"
        if not (0.0 < cmd.value <= 60.0):
            return False, f"step value must be in (0, 60] s, got {cmd.value}"
        t0, wall0 = self.sim.now_ns, time.perf_counter()
        target = t0 + int(round(cmd.value * 1e9))
        while self.sim.now_ns < target:
            self.ep.poll()
            self.sim.step_to(min(target, self.sim.now_ns + STEP_CHUNK_NS))
            self.ep.send_due()
            self._publish()
        wall = max(time.perf_counter() - wall0, 1e-9)
        self.clock_pub.put(ClockTick(stamp_ns=self.sim.now_ns, step_ns=self.sim.now_ns - t0,
                                     real_time_factor=(self.sim.now_ns - t0) / 1e9 / wall))
        return True, f"t_ns={self.sim.now_ns}"

    def teardown(self) -> None:
        if self.firmware_loop is not None:   # the firmware first, while its frames are answered
            code = self.firmware_loop.stop()
            self.log.info("firmware stopped (exit %s) at t=%.1f s", code, self.sim.now_ns / 1e9)
        self.stop_event.set()
        if self._runner_thread is not None:
            self._runner_thread.join(timeout=2.0)
        if self.endpoint is not None:
            for link in self.endpoint.links:
                link.close()
