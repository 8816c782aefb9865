"""Config of the ``sim`` service (TOML via --config), with units in every field.

personality: "px4" or "ardupilot". vehicle_file: vehicle TOML ("" = the default
deploy/vehicles/hexrotor.toml). clock: "realtime" (paced by the wall clock at ``speed``
sim s per wall s) or "lockstep" (a process that is the clock master over Zenoh: time moves
only on a ``step`` command and is published on the clock topic). In a lockstep stack
(stack clock = "lockstep", one process) the stack's executor drives the sim instead and
this field is not used. seed: wind/sensor/camera noise seed.
camera_enabled / camera_rate_hz [Hz] / camera: the downward camera and its renderer.
truth_rate_hz: GroundTruth publication rate on sim/truth [Hz].
links: where the MAVLink endpoint listens/sends (see LinksConfig).
backend: who flies the vehicle. "builtin": the personality's own autopilot (MAVLink
endpoint on links). "ardupilot-json": real ArduPilot SITL firmware over its JSON physics
interface (ardupilot_json: services/sim/ardupilot_lockstep.py); "px4-hil": real PX4 SITL
over its simulator MAVLink API (px4_hil: services/sim/px4_lockstep.py). With a firmware the
personality and links are not used: the firmware is the autopilot and serves MAVLink itself;
the firmware paces the world in lockstep, and truth and frames are stamped on the stack
clock when they are computed. firmware: the firmware binary the sim starts itself
(services/sim/firmware_process.py; none by default).
"""
from __future__ import annotations

from typing import Annotated, Literal

import msgspec
from msgspec import Meta

from services.sim.ardupilot_lockstep import ArduPilotJsonConfig
from services.sim.camera_render import CameraRenderConfig
from services.sim.firmware_process import FirmwareProcessConfig
from services.sim.mavlink_endpoint import EndpointConfig
from services.sim.px4_lockstep import Px4HilConfig

Port = Annotated[int, Meta(ge=0, le=65535)]


class LinksConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """MAVLink transports. PX4 SITL: UDP from gcs_local_port to gcs_remote_port (14550)
    and from offboard_local_port to offboard_remote_port (14540). ArduPilot SITL: a TCP
    server on tcp_port (5760). 0 as a local port = ephemeral; enable flags pick links;
    "auto" picks per personality (px4: both UDP, ardupilot: TCP).
    urls: in-process links ``inproc:NAME`` (services/runtime/mavlink_pipe.py) for a
    lockstep stack; when given they are the only links (no sockets are opened)."""

    host: str = "127.0.0.1"
    use: Literal["auto", "udp", "tcp", "both"] = "auto"
    gcs_local_port: Port = 18570
    gcs_remote_port: Port = 14550
    offboard_local_port: Port = 14580
    offboard_remote_port: Port = 14540
    tcp_port: Port = 5760
    urls: list[str] = []


class SimConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    personality: Literal["px4", "ardupilot"] = "px4"
    vehicle_file: str = ""
    clock: Literal["realtime", "lockstep"] = "realtime"
    speed: Annotated[float, Meta(gt=0.0, le=100.0)] = 1.0
    seed: int = 0
    camera_enabled: bool = True
    camera_rate_hz: Annotated[float, Meta(gt=0.0, le=200.0)] = 20.0
    camera: CameraRenderConfig = msgspec.field(default_factory=CameraRenderConfig)
    truth_rate_hz: Annotated[float, Meta(gt=0.0, le=1000.0)] = 50.0
    links: LinksConfig = msgspec.field(default_factory=LinksConfig)
    mavlink: EndpointConfig = msgspec.field(default_factory=EndpointConfig)
    backend: Literal["builtin", "ardupilot-json", "px4-hil"] = "builtin"
    ardupilot_json: ArduPilotJsonConfig = msgspec.field(default_factory=ArduPilotJsonConfig)
    px4_hil: Px4HilConfig = msgspec.field(default_factory=Px4HilConfig)
    firmware: FirmwareProcessConfig = msgspec.field(default_factory=FirmwareProcessConfig)
