"""The whole simulated vehicle in one object, stepped in simulated time (lockstep): physics
(RK4 at physics_rate_hz), wind, the autopilot state machine and its attitude loop (at
control_rate_hz), IMU and range finder, and the downward camera at its exposure instants.

This is the pure in-process API the experiment runner uses (no MAVLink, no Zenoh):

    sim = Simulator(load_vehicle(), SimOptions(personality="px4", camera_enabled=False))
    sim.start_offboard()                          # stream 1 s of idle setpoints, OFFBOARD, arm
    sim.step_to(sim.now_ns + 24_000_000)
    sim.set_attitude_target(0.0, 0.05, 0.0, 0.55) # acts from now
    sim.step_to(sim.now_ns + 50_000_000)
    sim.truth(); sim.drain_imu(); sim.drain_frames()

Time is integer ns from 0. ``step_to`` keeps the physics on its fixed grid (a step that
ends between grid points is split there). A setpoint acts from the instant it is received,
as on a real autopilot: the attitude loop runs at once on it, between its regular cycles,
so a companion that sends at a logical execution time (the bridge's LET scheduler,
DESIGN.md §1) gets exactly that instant.
"""
from __future__ import annotations

import collections
import logging
import math
import time
from typing import Literal

import msgspec
import numpy as np

from schemas.frames import from_euler
from schemas.messages import CameraFrame, CameraInfo, GroundTruth, ImuSample, RangeSample
from services.sim.attitude_control import AttitudeController
from services.sim.autopilot import Autopilot, CommandResult
from services.sim.camera_render import CameraRenderConfig, GroundCamera
from services.sim.physics import BodyState, HexrotorPhysics
from services.sim.sensors import ImuModel, RangeFinderModel
from services.sim.vehicle import VehicleConfig
from services.sim.wind import WindModel

log = logging.getLogger(__name__)


class SimOptions(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Run options of one simulated vehicle.

    personality: "px4" or "ardupilot". seed: seeds wind, sensors and camera noise.
    camera_enabled / camera_rate_hz: render frames at k / rate [Hz] (exposure instants).
    camera: the renderer's config (services/sim/camera_render.py).
    start_position_ned_m [m], start_yaw_rad [rad]: initial pose (on the ground if z >= 0).
    imu_buffer: how many undrained IMU samples are kept (oldest dropped, counted).
    motors: "autopilot" (the built-in personality flies the vehicle) or "external" (a real
    firmware does: ``set_motor_commands`` each of its frames; no periodic IMU, the firmware
    loop reads ``sample_imu`` at its own instants).
    """

    personality: str = "px4"
    seed: int = 0
    camera_enabled: bool = True
    camera_rate_hz: float = 20.0
    camera: CameraRenderConfig | None = msgspec.field(default_factory=CameraRenderConfig)
    start_position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_yaw_rad: float = 0.0
    imu_buffer: int = 2000
    frame_buffer: int = 20
    motors: Literal["autopilot", "external"] = "autopilot"


class Simulator:
    """See the module doc. Not thread-safe: one thread steps it."""

    def __init__(self, vehicle: VehicleConfig | None = None, options: SimOptions | None = None) -> None:
        self.vehicle = vehicle or VehicleConfig()
        self.options = options or SimOptions()
        v, o = self.vehicle, self.options
        root = np.random.default_rng(o.seed)
        self._rng_wind, self._rng_imu, self._rng_range, self._rng_cam = root.spawn(4)
        self.physics = HexrotorPhysics(v.airframe, v.ground_d_m)
        self.physics.reset(o.start_position_ned_m, o.start_yaw_rad)
        self.wind = WindModel(v.wind, self._rng_wind)
        self.controller = AttitudeController(v.attitude, v.airframe)
        self.autopilot = Autopilot(o.personality, v.airframe.hover_thrust(), v.hold)
        self.imu_model = ImuModel(v.imu, self._rng_imu)
        self.range_model = RangeFinderModel(v.range_finder)
        self.camera: GroundCamera | None = GroundCamera(o.camera) if o.camera_enabled else None
        self.now_ns = 0
        self._phys_ns = int(round(1e9 / v.physics_rate_hz))
        self._ctrl_ns = int(round(1e9 / v.control_rate_hz))
        self._imu_ns = max(self._ctrl_ns, int(round(1e9 / v.imu.rate_hz / self._ctrl_ns)) * self._ctrl_ns)
        self._range_ns = int(round(1e9 / v.range_finder.rate_hz))
        self._cam_ns = int(round(1e9 / o.camera_rate_hz))
        self._next_ctrl = 0
        self._next_imu, self._next_range, self._next_cam = self._imu_ns, self._range_ns, self._cam_ns
        self._last_ctrl_ns: int | None = None
        self._cmds = [0.0] * 6
        self._external = o.motors == "external"
        self._imu: collections.deque[ImuSample] = collections.deque(maxlen=o.imu_buffer)
        self._frames: collections.deque[CameraFrame] = collections.deque(maxlen=o.frame_buffer)
        self.last_imu: ImuSample | None = None
        self.last_range: RangeSample | None = None
        self.frames_rendered = 0
        self.render_times_s: collections.deque[float] = collections.deque(maxlen=10000)
        self._truth_seq = 0

    # -- stepping ------------------------------------------------------------------------
    @property
    def physics_step_ns(self) -> int:
        """The physics grid [ns] (1 / physics_rate_hz)."""
        return self._phys_ns

    def step_to(self, t_ns: int) -> None:
        """Advance simulated time to exactly t_ns (no-op if t_ns <= now)."""
        t_ns = int(t_ns)
        while self.now_ns < t_ns:
            t = self.now_ns
            if t >= self._next_ctrl and not self._external:
                self._control(t)
                self._next_ctrl += self._ctrl_ns
            t_next = min((t // self._phys_ns + 1) * self._phys_ns, t_ns)
            self.physics.step((t_next - t) * 1e-9, self._cmds, self.wind.wind_at(t))
            self.now_ns = t_next
            self._sample_sensors(t_next)

    def _control(self, t: int) -> None:
        dt = self._ctrl_ns * 1e-9 if self._last_ctrl_ns is None else max(1e-6, (t - self._last_ctrl_ns) * 1e-9)
        self._last_ctrl_ns = t
        st = self.physics.state(t)
        d = self.autopilot.update(t, st, dt)
        if not d.armed:
            self.controller.reset()
            self._cmds = [0.0] * 6
            return
        self._cmds = self.controller.update(st.q_wxyz, st.rates_radps, d.q_sp, d.thrust_norm, dt,
                                            rate_sp=d.rates_sp, landed=d.landed,
                                            idle_cmd=self.vehicle.airframe.motor_idle_cmd)

    def _sample_sensors(self, t: int) -> None:
        if t >= self._next_imu and not self._external:
            self._next_imu += self._imu_ns
            self.last_imu = self.imu_model.sample(self.physics.state(t), t, self._rng_imu)
            self._imu.append(self.last_imu)
        if t >= self._next_range:
            self._next_range += self._range_ns
            self.last_range = self.range_model.sample(self.physics.state(t), t, self._rng_range)
        if self.camera is not None and t >= self._next_cam:
            self._next_cam += self._cam_ns
            self._render(t)

    def _render(self, t: int) -> None:
        assert self.camera is not None
        t0 = time.perf_counter()
        img = self.camera.render(np.array(self.physics.p), np.array(self.physics.q), self._rng_cam)
        self.render_times_s.append(time.perf_counter() - t0)
        h, w = img.shape
        self._frames.append(CameraFrame(seq=self.frames_rendered, stamp_ns=t, width=w, height=h, step=w,
                                        data=img.tobytes()))
        self.frames_rendered += 1

    # -- inputs of a real firmware (motors = "external") -----------------------------------
    def set_motor_commands(self, cmds: list[float]) -> None:
        """Six rotor commands in [0, 1] (our rotor order, physics.rotor_positions), held
        until the next call (zero-order hold, as an ESC holds its last PWM)."""
        if not self._external:
            raise RuntimeError("set_motor_commands needs SimOptions(motors='external')")
        if len(cmds) != 6:
            raise ValueError(f"six motor commands expected, got {len(cmds)}")
        self._cmds = [float(c) for c in cmds]

    def sample_imu(self) -> ImuSample:
        """The IMU model read now (a firmware's sensor frame); kept as ``last_imu``."""
        self.last_imu = self.imu_model.sample(self.physics.state(self.now_ns), self.now_ns, self._rng_imu)
        return self.last_imu

    # -- inputs (the same autopilot paths MAVLink uses) -----------------------------------
    def set_attitude_target(self, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float) -> bool:
        """Attitude setpoint from Euler angles (ZYX) and thrust in the personality's
        semantics (px4: normalised 0..1; ardupilot: climb rate 0..1 unless GUID_OPTIONS
        bit 3), acting from now. False if rejected (NaN...)."""
        vals = (roll_rad, pitch_rad, yaw_rad, thrust)
        if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in vals):
            self.autopilot.rejected_setpoints += 1
            return False
        return self.set_attitude_target_q(from_euler(roll_rad, pitch_rad, yaw_rad), thrust)

    def set_attitude_target_q(self, q_wxyz, thrust: float | None, rates_radps=None) -> bool:
        """Quaternion (body FRD -> NED) form, as SET_ATTITUDE_TARGET carries it (None fields
        keep the previous setpoint's). The attitude loop runs on it at once unless its
        regular cycle is due now anyway (the next step_to runs it)."""
        ok = self.autopilot.attitude_target(self.now_ns, q_wxyz=q_wxyz, rates_radps=rates_radps, thrust=thrust)
        if ok and self.now_ns < self._next_ctrl:
            self._control(self.now_ns)
        return ok

    def arm(self, arm: bool = True, force: bool = False) -> CommandResult:
        return self.autopilot.arm(self.now_ns, arm, force)

    def set_mode(self, name: str) -> CommandResult:
        """Switch mode by name ("OFFBOARD", "POSCTL", "GUIDED_NOGPS", "LAND", ...)."""
        return self.autopilot.set_mode_by_name(self.now_ns, name)

    def start_offboard(self, stream_s: float = 1.05, rate_hz: float = 50.0) -> None:
        """Get under external attitude control the way a companion computer does: stream
        level zero-thrust setpoints for stream_s, switch to OFFBOARD (px4) / GUIDED_NOGPS
        with GUID_OPTIONS bit 3 (ardupilot: thrust is then normalised like px4), and arm.
        Raises RuntimeError naming the refusal."""
        ap = self.autopilot
        ap.p.prepare_offboard(ap)
        period = int(1e9 / rate_hz)
        end = self.now_ns + int(stream_s * 1e9)
        while self.now_ns < end:
            self.set_attitude_target(0.0, 0.0, 0.0, 0.0)
            self.step_to(self.now_ns + period)
        self.set_attitude_target(0.0, 0.0, 0.0, 0.0)
        for res in (self.set_mode(ap.p.offboard_mode), self.arm(True)):
            if not res.accepted:
                raise RuntimeError(f"start_offboard: {res.reason}")

    # -- outputs ---------------------------------------------------------------------------
    def state(self) -> BodyState:
        return self.physics.state(self.now_ns)

    def truth(self) -> GroundTruth:
        """Ground truth now (like a motion-capture system), stamp = sim time."""
        p = self.physics
        self._truth_seq += 1
        return GroundTruth(seq=self._truth_seq, stamp_ns=self.now_ns, position_ned_m=p.p,
                           velocity_ned_mps=p.v, q_wxyz=p.q, rates_radps=p.w)

    def imu(self) -> ImuSample | None:
        """Latest IMU sample (None before the first)."""
        return self.last_imu

    def drain_imu(self) -> list[ImuSample]:
        """Every IMU sample since the last drain, oldest first."""
        out = list(self._imu)
        self._imu.clear()
        return out

    def range(self) -> RangeSample | None:
        return self.last_range

    def drain_frames(self) -> list[CameraFrame]:
        """Camera frames rendered since the last drain (stamp = exposure instant)."""
        out = list(self._frames)
        self._frames.clear()
        return out

    def next_exposure_ns(self) -> int | None:
        """Sim time of the next camera exposure (None: no camera)."""
        return self._next_cam if self.camera is not None else None

    def camera_info(self) -> CameraInfo | None:
        return self.camera.camera_info() if self.camera is not None else None
