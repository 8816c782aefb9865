"""The bridge's config (deploy/bridge.toml; docs/bridge.md explains every field).

Units are in the field names. Loaded with ``schemas.stack.load_toml_struct``.
"""
from __future__ import annotations

import argparse
import math
from typing import Annotated, Literal

import msgspec
from msgspec import Meta

from bridge.fcu_estimate import FcuEstimateConfig
from bridge.vision_out import VisionOutConfig

PosFloat = Annotated[float, Meta(gt=0.0)]
Fraction = Annotated[float, Meta(ge=0.0, le=1.0)]


class LinkConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The MAVLink connection.

    url: connection string: ``udpin:127.0.0.1:14540`` (PX4 SITL offboard port),
    ``udpout:HOST:PORT``, ``tcp:127.0.0.1:5760`` (ArduPilot SITL), ``/dev/ttyACM0:921600``.
    system_id / component_id: ours (MAV_COMP_ID_ONBOARD_COMPUTER = 191).
    signing_key_file: file holding the MAVLink 2 signing key as 64 hex chars (32 bytes; text
    that is not all hex is a passphrase, hashed with SHA-256 as MAVProxy's ``signing setup``
    does; schemas.mavlink_protocol.signing_key); "" = unsigned.
    signing_link_id: our link id in signatures.
    signing: "auto" (default): a real link (serial, or any address that is not loopback,
    0.0.0.0 included) must sign, so it needs ``signing_key_file``; loopback and in-process
    links sign only when a key file is given. "on": always sign. "off": never (a real
    vehicle then obeys anyone on its link).
    heartbeat_period_s: our HEARTBEAT period [s]. connection_timeout_s: no autopilot
    HEARTBEAT for this long -> disconnected, and a udpin link releases the peer's address
    (its system/component ids stay locked) [s].
    px4_gcs_heartbeat: also send a HEARTBEAT of MAV_TYPE_GCS (component 190) to PX4, which
    sends STATUSTEXT only to links where it has seen a ground station.
    tlog_path: write a .tlog of the link there ("" = none); an existing file is never
    overwritten (a numbered name is taken instead); ``{time}`` becomes the UTC start time.
    gcs_url: ground-station forwarding as MAVROS's gcs_url ("" = none; e.g.
    ``udpout:127.0.0.1:14550`` or ``udpin:127.0.0.1:14551``; bridge/gcs_forward.py).
    gcs_allow_while_flying: messages (``SET_ATTITUDE_TARGET``) or commands
    (``MAV_CMD_NAV_LAND``) the ground station may still send while the stack flies; every
    other control message, arming and mode change from it is dropped then.
    """

    url: str = "udpin:127.0.0.1:14540"
    system_id: Annotated[int, Meta(ge=1, le=255)] = 1
    component_id: Annotated[int, Meta(ge=1, le=255)] = 191
    signing_key_file: str = ""
    signing_link_id: Annotated[int, Meta(ge=0, le=255)] = 1
    signing: Literal["auto", "on", "off"] = "auto"
    heartbeat_period_s: PosFloat = 1.0
    connection_timeout_s: PosFloat = 3.0
    px4_gcs_heartbeat: bool = True
    tlog_path: str = ""
    gcs_url: str = ""
    gcs_allow_while_flying: list[str] = msgspec.field(default_factory=list)


class SetpointConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Input limits U (DESIGN.md §6 step 2) and the thrust model.

    max_tilt_rad: |roll|, |pitch| clamp [rad] (30 deg). thrust_accel_min/max_mps2: clamp of
    the specific-thrust deviation [m/s^2]. hover_thrust: normalised thrust that hovers
    (PX4 MPC_THR_HOVER / ArduPilot MOT_THST_HOVER); hover_thrust_from_autopilot: read that
    parameter at connection and use it instead. thrust_min/max: clamp of the 0..1 thrust.
    gravity_mps2 [m/s^2].
    ardupilot_thrust: "climb_rate" (ArduCopter default, GUID_OPTIONS bit 3 clear) or
    "thrust" (bit 3 set). GUID_OPTIONS is read at every connection and must agree: on a
    mismatch the bridge streams nothing and refuses arm / offboard, saying why.
    ardupilot_set_guid_options: instead PARAM_SET GUID_OPTIONS to match ``ardupilot_thrust``
    at connection; ArduPilot stores every PARAM_SET in its permanent parameters (EEPROM), so
    this changes the vehicle for every later flight, with any companion: off by default.
    ardupilot_angle_boost: the autopilot's ATC_ANGLE_BOOST (ArduCopter default 1: it divides
    the thrust by the cosine of the target tilt itself, AC_AttitudeControl_Multi::
    get_throttle_boosted); the bridge then sends thrust without tilt compensation (false:
    the bridge compensates). Read at connection; a different answer blocks like GUID_OPTIONS.
    ardupilot_climb_gain_s: climb rate [m/s] per m/s^2 of thrust_accel in climb-rate mode
    [s]. ardupilot_speed_up/dn_mps: the autopilot's WPNAV_SPEED_UP / WPNAV_SPEED_DN [m/s]
    (thrust 1 / 0 of the climb-rate scale).
    hover_learn_gain_per_s: rate of the in-flight hover-thrust estimate (1 / its time
    constant) [1/s]; 0 = off. hover_learn_max_fraction: the learned hover thrust stays
    within this fraction of the parameter's [1]. hover_learn_min_height_m: both learners
    learn only above this height of the estimate (NED origin on the ground) [m].
    trim_learn_gain_per_s: rate of the in-flight attitude-trim estimate (bridge/tilt_trim.py;
    1 / its time constant) [1/s]; 0 = off. trim_learn_max_mps2: bound of the horizontal
    acceleration it cancels [m/s^2] (0.3 = a trim of 1.75 deg). trim_learn_max_jerk_mps3: it
    learns only while the horizontal acceleration asked for changes by at most this much
    (steady flight; a manoeuvre's residual is the attitude loop's lag, not a trim) [m/s^3].
    """

    max_tilt_rad: Annotated[float, Meta(gt=0.0, le=math.pi / 2)] = math.radians(30.0)
    thrust_accel_min_mps2: float = -5.0
    thrust_accel_max_mps2: float = 5.0
    hover_thrust: Annotated[float, Meta(gt=0.0, lt=1.0)] = 0.5
    hover_thrust_from_autopilot: bool = True
    thrust_min: Fraction = 0.05
    thrust_max: Fraction = 0.95
    gravity_mps2: PosFloat = 9.80665
    ardupilot_thrust: Literal["climb_rate", "thrust"] = "climb_rate"
    ardupilot_set_guid_options: bool = False
    ardupilot_angle_boost: bool = True
    ardupilot_climb_gain_s: PosFloat = 0.5
    ardupilot_speed_up_mps: PosFloat = 2.5
    ardupilot_speed_dn_mps: PosFloat = 1.5
    hover_learn_gain_per_s: Annotated[float, Meta(ge=0.0, le=5.0)] = 0.2
    hover_learn_max_fraction: Annotated[float, Meta(ge=0.0, le=0.5)] = 0.15
    hover_learn_min_height_m: Annotated[float, Meta(ge=0.0)] = 0.3
    trim_learn_gain_per_s: Annotated[float, Meta(ge=0.0, le=5.0)] = 0.2
    trim_learn_max_mps2: Annotated[float, Meta(ge=0.0, le=2.0)] = 0.3
    trim_learn_max_jerk_mps3: Annotated[float, Meta(ge=0.0)] = 0.3


class FailsafeConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """DESIGN.md §6 step 3.

    stale_after_s: no new setpoint for this long -> level hover [s].
    critical_services: liveliness tokens whose loss -> level hover.
    safe_mode_after_s: time in level hover before asking for the autopilot's safe mode [s].
    px4_safe_mode: "AUTO.LAND", "POSCTL", "ALTCTL" or "AUTO.LOITER".
    ardupilot_safe_mode: "LAND", "ALT_HOLD" or "LOITER".
    level_hover_max_s: level hover is streamed at most this long after the failsafe began;
    then the stream stops and the autopilot's own offboard-loss failsafe acts [s].
    producer_service: the service publishing control/setpoint; while its liveliness token
    is absent an armed vehicle gets idle thrust only outside the failsafe, and ``offboard``
    is refused to an armed vehicle.
    safe_mode_retry_s: the safe mode is asked for again this long after the last request
    was answered (or timed out) while the autopilot does not report it [s].
    brake_gain_per_s: the level hover's brake: horizontal acceleration -gain * v from the
    last good velocity estimate (state/estimate), i.e. 1 / the velocity's time constant
    [1/s]; 0 = no brake. brake_max_tilt_rad: clamp of the brake's tilt [rad].
    brake_max_s: the brake acts at most this long after the failsafe began [s].
    brake_estimate_max_age_s: an estimate older than this at the failsafe's start is not
    used [s].
    """

    stale_after_s: PosFloat = 0.25
    critical_services: list[str] = msgspec.field(default_factory=lambda: ["mpc", "fusion", "vo"])
    safe_mode_after_s: Annotated[float, Meta(ge=0.0)] = 1.0
    px4_safe_mode: Literal["AUTO.LAND", "POSCTL", "ALTCTL", "AUTO.LOITER"] = "AUTO.LAND"
    ardupilot_safe_mode: Literal["LAND", "ALT_HOLD", "LOITER"] = "LAND"
    level_hover_max_s: PosFloat = 5.0
    producer_service: str = "mpc"
    safe_mode_retry_s: PosFloat = 1.0
    brake_gain_per_s: Annotated[float, Meta(ge=0.0, le=10.0)] = 1.5
    brake_max_tilt_rad: Annotated[float, Meta(ge=0.0, le=0.35)] = 0.17
    brake_max_s: Annotated[float, Meta(ge=0.0)] = 3.0
    brake_estimate_max_age_s: PosFloat = 0.5


class AdmissionConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The setpoint admission window (bridge/admission.py).

    late_budget_s: a setpoint whose apply_at_ns is older than this is dropped, a younger
    late one is applied at once and counted late [s]. max_contract_delta_s: the largest
    delta_k of the contract profiles in use [s]; margin_s: added to it for transport [s]:
    an apply_at_ns further ahead than their sum is dropped. max_rate_hz: setpoints admitted
    per second at most, on average [Hz] (the MPC sends one per frame); burst: how many may
    come back to back above that rate [setpoints].
    """

    late_budget_s: Annotated[float, Meta(ge=0.0)] = 0.05
    max_contract_delta_s: Annotated[float, Meta(ge=0.0)] = 0.1
    margin_s: Annotated[float, Meta(ge=0.0)] = 0.02
    max_rate_hz: Annotated[float, Meta(gt=0.0, le=1000.0)] = 40.0
    burst: Annotated[int, Meta(ge=1, le=100)] = 4


class TelemetryConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Stream rates asked for with MAV_CMD_SET_MESSAGE_INTERVAL [Hz] (0 = leave as is).

    timesync_period_s: TIMESYNC request period [s] (0 = never; the one-way filter only).
    offset_window_s: window of the clock-offset minimum filters [s].
    """

    imu_hz: Annotated[float, Meta(ge=0.0)] = 200.0
    attitude_hz: Annotated[float, Meta(ge=0.0)] = 100.0
    range_hz: Annotated[float, Meta(ge=0.0)] = 20.0
    sys_status_hz: Annotated[float, Meta(ge=0.0)] = 2.0
    timesync_period_s: Annotated[float, Meta(ge=0.0)] = 1.0
    offset_window_s: PosFloat = 10.0


class BridgeConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The whole bridge.

    stream_rate_hz: setpoint re-send rate between MPC outputs [Hz] (PX4 needs > 2 Hz).
    status_period_s: fcu/status period [s]. command_timeout_s: COMMAND_ACK wait per try [s];
    command_retries: re-sends after a timeout. offboard_prestream_s: setpoints streamed
    before asking PX4 for OFFBOARD [s] (PX4 needs >= 1 s). offboard_confirm_timeout_s: after
    the ACK, the HEARTBEAT must report the offboard mode within this [s]; the same bound
    holds for ``arm`` / ``disarm`` (the reported armed state), ``land`` and ``hold`` (the
    reported mode). queue_len: pending setpoints kept.
    px4_hold_mode / ardupilot_hold_mode: the autopilot's own mode the ``hold`` verb asks
    for (the stack's setpoints are then no longer followed).
    """

    link: LinkConfig = msgspec.field(default_factory=LinkConfig)
    fcu_estimate: FcuEstimateConfig = msgspec.field(default_factory=FcuEstimateConfig)
    vision_out: VisionOutConfig = msgspec.field(default_factory=VisionOutConfig)
    setpoint: SetpointConfig = msgspec.field(default_factory=SetpointConfig)
    failsafe: FailsafeConfig = msgspec.field(default_factory=FailsafeConfig)
    telemetry: TelemetryConfig = msgspec.field(default_factory=TelemetryConfig)
    admission: AdmissionConfig = msgspec.field(default_factory=AdmissionConfig)
    stream_rate_hz: Annotated[float, Meta(ge=10.0, le=500.0)] = 50.0
    status_period_s: PosFloat = 0.2
    command_timeout_s: PosFloat = 1.0
    command_retries: Annotated[int, Meta(ge=0, le=10)] = 2
    offboard_prestream_s: Annotated[float, Meta(ge=0.0)] = 1.2
    offboard_confirm_timeout_s: PosFloat = 3.0
    queue_len: Annotated[int, Meta(ge=1)] = 64
    px4_hold_mode: Literal["AUTO.LOITER", "POSCTL", "ALTCTL"] = "AUTO.LOITER"
    ardupilot_hold_mode: Literal["LOITER", "ALT_HOLD"] = "ALT_HOLD"


def add_link_arguments(parser: argparse.ArgumentParser) -> None:
    """The bridge's command-line options that override link fields."""
    g = parser.add_argument_group("mavlink")
    g.add_argument("--url", help="MAVLink URL, overrides link.url (udpin:0.0.0.0:14540, "
                                 "tcp:127.0.0.1:5760, /dev/ttyACM0:921600, inproc:NAME)")
    g.add_argument("--signing-key-file", help="MAVLink 2 signing key file (64 hex chars or a passphrase)")


def with_overrides(cfg: BridgeConfig, args: argparse.Namespace) -> BridgeConfig:
    """The config with the command line's --url / --signing-key-file applied."""
    link = cfg.link
    if getattr(args, "url", None):
        link = msgspec.structs.replace(link, url=args.url)
    if getattr(args, "signing_key_file", None):
        link = msgspec.structs.replace(link, signing_key_file=args.signing_key_file)
    return msgspec.structs.replace(cfg, link=link)
