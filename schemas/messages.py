"""The messages of the bus (DESIGN.md §4), one msgspec Struct each.

Conventions (DESIGN.md §2), the same in every field below:

- world frame local NED (x north, y east, z down, origin at home); body frame FRD;
- attitude as a unit quaternion ``(w, x, y, z)`` rotating body FRD -> world NED;
- SI units, with the unit in the field name (``_m``, ``_mps``, ``_rad``, ``_s``, ``_w``);
- time as integer nanoseconds on the stack clock (``*_ns``);
- every message has ``seq`` (per-publisher counter) and ``stamp_ns``: the time of
  the measurement the message is about, not of sending.

Covariances are 6x6 row-major over ``[p_n, p_e, p_d, v_n, v_e, v_d]`` (m^2, m^2/s, m^2/s^2)
flattened to 36 floats. Structs are ``array_like`` (encoded as MessagePack arrays):
small on the wire and fast; new fields are only ever appended, with defaults.
"""
from __future__ import annotations

from typing import Annotated, Literal

import msgspec
from msgspec import Meta

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
NonNegInt = Annotated[int, Meta(ge=0)]
#: a 6x6 row-major covariance over [p, v]: exactly 36 numbers (another length is refused on decode)
Cov6 = Annotated[list[float], Meta(min_length=36, max_length=36)]

#: Quality flag values shared by VoEstimate and StateEstimate.
QUALITY_OK = 0
QUALITY_DEGRADED = 1
QUALITY_LOST = 2
Quality = Annotated[int, Meta(ge=0, le=2)]


class Message(msgspec.Struct, array_like=True, kw_only=True):
    """Header of every message.

    seq: per-publisher sequence number, +1 per message.
    stamp_ns: time of the measurement the message describes [ns, stack clock].
    """

    seq: NonNegInt = 0
    stamp_ns: int = 0


class CameraFrame(Message, kw_only=True):
    """One image. ``stamp_ns`` is the mid-exposure instant [ns].

    encoding: only ``mono8`` is produced by the stack (one byte per pixel).
    data: ``height * step`` bytes, row-major.
    """

    width: Annotated[int, Meta(ge=1, le=16384)]
    height: Annotated[int, Meta(ge=1, le=16384)]
    step: Annotated[int, Meta(ge=1)]
    encoding: Literal["mono8"] = "mono8"
    camera_id: str = "down"
    data: bytes = b""

    def __post_init__(self) -> None:
        if self.step < self.width:
            raise ValueError(f"step {self.step} < width {self.width}")
        if len(self.data) != self.step * self.height:
            raise ValueError(
                f"data has {len(self.data)} bytes, expected step*height = {self.step * self.height}"
            )


class CameraInfo(Message, kw_only=True):
    """Pinhole intrinsics and mounting of a camera (OpenCV conventions).

    k: camera matrix [fx, 0, cx, 0, fy, cy, 0, 0, 1] in pixels, row-major.
    d: distortion coefficients of ``distortion_model`` (OpenCV order k1 k2 p1 p2 k3...).
    q_body_cam: rotation camera optical frame -> body FRD, quaternion (w, x, y, z).
    t_body_cam_m: camera origin in the body frame [m].
    rectified: True when frames published with this info are already undistorted.
    """

    width: Annotated[int, Meta(ge=1)]
    height: Annotated[int, Meta(ge=1)]
    k: tuple[float, float, float, float, float, float, float, float, float]
    d: list[float] = []
    distortion_model: Literal["plumb_bob", "none"] = "plumb_bob"
    q_body_cam: Quat = (1.0, 0.0, 0.0, 0.0)
    t_body_cam_m: Vec3 = (0.0, 0.0, 0.0)
    rectified: bool = False
    camera_id: str = "down"


class ImuSample(Message, kw_only=True):
    """IMU reading in body FRD.

    accel_mps2: specific force (what an accelerometer measures; +g*(-z_body) at rest) [m/s^2].
    gyro_radps: angular rate [rad/s].
    """

    accel_mps2: Vec3
    gyro_radps: Vec3


class AttitudeSample(Message, kw_only=True):
    """Autopilot attitude estimate.

    q_wxyz: body FRD -> world NED. rates_radps: body angular rate [rad/s].
    """

    q_wxyz: Quat
    rates_radps: Vec3 = (0.0, 0.0, 0.0)


class RangeSample(Message, kw_only=True):
    """Downward range finder.

    distance_m: measured range along the sensor axis [m] (NaN when no return).
    min_m, max_m: valid range [m]. quality: 0..100 signal quality, -1 unknown (MAVLink).
    """

    distance_m: float
    min_m: float = 0.05
    max_m: float = 10.0
    quality: Annotated[int, Meta(ge=-1, le=100)] = -1


class VoEstimate(Message, kw_only=True):
    """Visual odometry output for one frame. ``stamp_ns`` is the frame's exposure time.

    position_ned_m, velocity_ned_mps: estimate at the frame instant.
    covariance: 6x6 row-major over [p, v] (see module doc).
    mode_id: the contract mode the frame was processed under.
    compute_time_s: processing time actually used for this frame [s].
    deadline_s: the mode's delta [s]; deadline_met: compute_time_s <= deadline_s.
    quality: 0 ok, 1 degraded (few features, early stop), 2 lost (do not fuse).
    n_features: corners tracked / inliers used.
    source: "vo" for the visual odometry, "injected" for the truth-injected estimator,
    "autopilot" for the autopilot's own EKF through the bridge (bridge/fcu_estimate.py),
    "mocap" for motion capture (services/mocap).
    """

    frame_seq: NonNegInt
    position_ned_m: Vec3
    velocity_ned_mps: Vec3
    covariance: Cov6
    mode_id: NonNegInt
    compute_time_s: Annotated[float, Meta(ge=0.0)]
    deadline_s: Annotated[float, Meta(ge=0.0)]
    deadline_met: bool
    quality: Quality = QUALITY_OK
    n_features: NonNegInt = 0
    has_velocity: bool = True
    source: Literal["vo", "injected", "autopilot", "mocap"] = "vo"


class StateEstimate(Message, kw_only=True):
    """Fused state. For ``kind="frame"``, ``stamp_ns`` is the frame instant t_s,k
    (what the MPC's model uses, DESIGN.md §1); for ``kind="current"`` it is now.

    frame_seq: the camera frame k this estimate belongs to (kind="frame").
    mode_id: contract mode of the VO measurement fused for frame k.
    nis: normalised innovation squared of the last VO update (chi-square, dof 3).
    """

    position_ned_m: Vec3
    velocity_ned_mps: Vec3
    covariance: Cov6
    kind: Literal["frame", "current"] = "frame"
    frame_seq: NonNegInt = 0
    mode_id: NonNegInt = 0
    quality: Quality = QUALITY_OK
    nis: float = 0.0


class ContractViolation(Message, kw_only=True):
    """The VO's contract monitor on mode ``mode_id`` (services/vo/contract_monitor.py).

    violated: True when the mode is breaking its contract (delivered delay over delta, or
    innovation error over epsilon, on more than the allowed share of its recent frames, or
    LOST frames in a row); False when a blocked mode is shown good again. reason: "delay",
    "error", "lost" or "cleared".
    frame_seq: the frame that decided it. delay_s / delta_s: delivered delay and the
    contract's delta [s]; error_m / epsilon_m: innovation error and the contract's epsilon
    [m]; broken_fraction: share of the window's frames that broke the contract [0..1].
    """

    mode_id: NonNegInt
    violated: bool
    reason: str
    frame_seq: NonNegInt = 0
    delay_s: float = 0.0
    delta_s: float = 0.0
    error_m: float = 0.0
    epsilon_m: float = 0.0
    broken_fraction: float = 0.0


class Contract(Message, kw_only=True):
    """The estimator mode the MPC asks for, effective from frame ``from_frame_seq``.

    delta_s: deadline of the mode [s]; epsilon_m: error bound of the mode [m].
    """

    mode_id: NonNegInt
    from_frame_seq: NonNegInt
    delta_s: Annotated[float, Meta(ge=0.0)]
    epsilon_m: Annotated[float, Meta(ge=0.0)]


class AttitudeSetpoint(Message, kw_only=True):
    """MPC output u_k = [roll, pitch, thrust_accel] (DESIGN.md §2). ``stamp_ns`` = t_s,k.

    roll_rad, pitch_rad: desired tilt [rad]; yaw held at yaw_rad [rad].
    thrust_accel_mps2: specific-thrust deviation from hover, positive = more thrust [m/s^2].
    apply_at_ns: logical execution time t_s,k + delta_k (DESIGN.md §1) [ns].
    frame_seq, mode_id: the frame and contract mode this input was computed for.
    """

    roll_rad: float
    pitch_rad: float
    thrust_accel_mps2: float
    apply_at_ns: int
    yaw_rad: float = 0.0
    frame_seq: NonNegInt = 0
    mode_id: NonNegInt = 0


class ControllerStatus(Message, kw_only=True):
    """Per-step MPC diagnostics. Lists are indexed like the profile's modes.

    costs: optimal cost J*_(delta,eps) per mode (inf when infeasible).
    feasible: QP solved per mode. solve_time_s: per-mode OSQP time [s].
    chosen_mode: argmin mode, the contract for frame k+1.
    fallback: "" when the QP result was used, else "shifted", "feedback" or "hold".
    flags: short reasons (e.g. "nan_estimate", "infeasible").
    """

    frame_seq: NonNegInt
    chosen_mode: int
    costs: list[float]
    feasible: list[bool]
    solve_time_s: list[float]
    controller: str = "rampc"
    fallback: str = ""
    flags: list[str] = []


class VehicleStatus(Message, kw_only=True):
    """Bridge view of the autopilot (``fcu/status``).

    setpoint_age_s: time since the last accepted setpoint [s].
    failsafe: "" or the active fallback ("stale_setpoint", "dead:<service>", ...).
    late_setpoints: count of setpoints that arrived after their apply_at_ns.
    hover_thrust: normalised hover thrust the bridge uses, learned in flight (0: climb-rate
    semantics, the autopilot holds the height itself).
    trim_accel_ne_mps2: the horizontal acceleration (north, east) the bridge's attitude trim
    cancels, learned in flight [m/s^2]; its angle is about |a| / g [rad] (the autopilot's
    level is off by that much: AHRS_TRIM_X/Y, SENS_BOARD_X/Y_OFF).
    """

    connected: bool
    armed: bool
    mode: str
    autopilot: Literal["px4", "ardupilot", "unknown"] = "unknown"
    offboard: bool = False
    failsafe: str = ""
    setpoint_age_s: float = 0.0
    late_setpoints: NonNegInt = 0
    rejected_setpoints: NonNegInt = 0
    battery_v: float = 0.0
    message: str = ""
    hover_thrust: float = 0.0
    trim_accel_ne_mps2: tuple[float, float] = (0.0, 0.0)


class GroundTruth(Message, kw_only=True):
    """True vehicle state from the sim or a motion-capture system (``sim/truth``)."""

    position_ned_m: Vec3
    velocity_ned_mps: Vec3
    q_wxyz: Quat
    rates_radps: Vec3 = (0.0, 0.0, 0.0)


class ClockTick(Message, kw_only=True):
    """Simulated time (``clock``); ``stamp_ns`` is the new stack time [ns].

    step_ns: the increment since the last tick [ns]. real_time_factor: sim s per wall s.
    """

    step_ns: NonNegInt = 0
    real_time_factor: float = 0.0


class TopicStats(msgspec.Struct, array_like=True, kw_only=True):
    """Traffic of one topic seen by one node. rate_hz over the last health period."""

    key: str
    direction: Literal["in", "out"]
    count: NonNegInt = 0
    rate_hz: float = 0.0
    drops: NonNegInt = 0
    decode_errors: NonNegInt = 0


class Health(Message, kw_only=True):
    """Published at 1 Hz by every node on ``health/<service>``.

    state: "starting", "running", "degraded", "stopping".
    cpu_s: process CPU time (user + system) [s]. uptime_s [s].
    """

    service: str
    state: Literal["starting", "running", "degraded", "stopping"]
    pid: int = 0
    uptime_s: float = 0.0
    cpu_s: float = 0.0
    topics: list[TopicStats] = []
    decode_errors: NonNegInt = 0
    drops: NonNegInt = 0
    last_error: str = ""
    flags: list[str] = []


class Command(Message, kw_only=True):
    """A request to one service on ``cmd/<service>`` (e.g. "arm", "land", "shutdown").

    request_id: echoed in the reply. argument/value: verb-specific string / number.
    """

    target: str
    verb: str
    request_id: NonNegInt = 0
    argument: str = ""
    value: float = 0.0


class CommandReply(Message, kw_only=True):
    """Answer to a Command on ``cmd/<service>/reply``."""

    request_id: NonNegInt
    ok: bool
    message: str = ""


ALL_MESSAGES: tuple[type[Message], ...] = (
    CameraFrame, CameraInfo, ImuSample, AttitudeSample, RangeSample, VoEstimate,
    StateEstimate, Contract, ContractViolation, AttitudeSetpoint, ControllerStatus, VehicleStatus,
    GroundTruth, ClockTick, Health, Command, CommandReply,
)
