"""Key expressions and QoS classes of the bus (DESIGN.md §4).

A key is ``cf/<vehicle>/<suffix>``. Each Topic names one suffix, one message type and
one QoS class; ``TOPICS`` is the registry. A type's *default* topic is the first one
registered for it (``topic_for(StateEstimate)`` -> ``state/estimate``); the same type
may travel on more topics (a CameraFrame on ``camera/frame`` and on ``sim/camera``).
Suffixes with ``{service}`` are templates filled per service (health, commands).
"""
from __future__ import annotations

import enum

import msgspec

from schemas import messages as m


class QoS(enum.Enum):
    """Delivery class of a topic; services/runtime maps it to Zenoh settings.

    CONTROL: setpoints, contracts, commands: reliable, express, real-time priority, block.
    STATE: estimates and sensor samples: reliable, express, interactive priority, drop.
    FRAME: images: best effort, data priority, dropped when congested.
    STATUS: health and diagnostics: best effort, background priority, drop.
    """

    CONTROL = "control"
    STATE = "state"
    FRAME = "frame"
    STATUS = "status"


class Topic(msgspec.Struct, frozen=True):
    """One entry of the registry. suffix: key after ``cf/<vehicle>/``."""

    suffix: str
    type: type
    qos: QoS
    doc: str = ""

    def key(self, vehicle: str, service: str = "") -> str:
        """Full key expression for a vehicle (and service, for templated suffixes)."""
        suffix = self.suffix.format(service=service or "*")
        return f"cf/{vehicle}/{suffix}"


TOPICS: tuple[Topic, ...] = (
    Topic("camera/frame", m.CameraFrame, QoS.FRAME, "rectified mono8 frames from ingest"),
    Topic("camera/info", m.CameraInfo, QoS.STATUS, "intrinsics of camera/frame"),
    Topic("fcu/imu", m.ImuSample, QoS.STATE, "autopilot IMU (HIGHRES_IMU)"),
    Topic("fcu/attitude", m.AttitudeSample, QoS.STATE, "autopilot attitude"),
    Topic("fcu/range", m.RangeSample, QoS.STATE, "downward range finder"),
    Topic("fcu/status", m.VehicleStatus, QoS.STATUS, "bridge view of the autopilot"),
    Topic("vo/estimate", m.VoEstimate, QoS.STATE, "VO / injected estimator output"),
    Topic("vo/contract", m.Contract, QoS.CONTROL, "mode for the next frame, from the MPC"),
    Topic("vo/violation", m.ContractViolation, QoS.CONTROL, "contract monitor: a mode breaking / kept again"),
    Topic("state/estimate", m.StateEstimate, QoS.STATE, "fused state at the frame instant"),
    Topic("state/current", m.StateEstimate, QoS.STATE, "fused state propagated to now"),
    Topic("control/setpoint", m.AttitudeSetpoint, QoS.CONTROL, "MPC input u_k with apply_at_ns"),
    Topic("control/status", m.ControllerStatus, QoS.STATUS, "per-step MPC diagnostics"),
    Topic("sim/truth", m.GroundTruth, QoS.STATE, "true state (sim or motion capture)"),
    Topic("sim/camera", m.CameraFrame, QoS.FRAME, "raw frames rendered by the sim"),
    Topic("sim/camera_info", m.CameraInfo, QoS.STATUS, "intrinsics of sim/camera"),
    Topic("clock", m.ClockTick, QoS.CONTROL, "simulated time in lockstep runs"),
    Topic("health/{service}", m.Health, QoS.STATUS, "1 Hz node health"),
    Topic("cmd/{service}", m.Command, QoS.CONTROL, "requests to a service"),
    Topic("cmd/{service}/reply", m.CommandReply, QoS.CONTROL, "answers of a service"),
)

_BY_SUFFIX = {t.suffix: t for t in TOPICS}
_DEFAULT: dict[type, Topic] = {}
for _t in TOPICS:
    _DEFAULT.setdefault(_t.type, _t)


def topic_for(what: type | str | Topic) -> Topic:
    """The topic for a message type (its default), a suffix, or a Topic itself.

    Raises KeyError naming the unknown type or suffix.
    """
    if isinstance(what, Topic):
        return what
    if isinstance(what, str):
        try:
            return _BY_SUFFIX[what]
        except KeyError:
            raise KeyError(f"unknown topic suffix {what!r}; known: {sorted(_BY_SUFFIX)}") from None
    try:
        return _DEFAULT[what]
    except KeyError:
        raise KeyError(f"{what!r} is not a registered message type") from None


def key_for(what: type | str | Topic, vehicle: str, service: str = "") -> str:
    """Full key expression ``cf/<vehicle>/<suffix>``."""
    return topic_for(what).key(vehicle, service)


def match_key(key: str) -> tuple[str, Topic, str] | None:
    """Parse ``cf/<vehicle>/<suffix>`` -> (vehicle, topic, service) or None if unknown."""
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != "cf":
        return None
    vehicle, rest = parts[1], parts[2:]
    suffix = "/".join(rest)
    if suffix in _BY_SUFFIX:
        return vehicle, _BY_SUFFIX[suffix], ""
    for t in TOPICS:
        tparts = t.suffix.split("/")
        if "{service}" in t.suffix and len(tparts) == len(rest):
            service = [r for tp, r in zip(tparts, rest, strict=True) if tp == "{service}"]
            if all(tp == r or tp == "{service}" for tp, r in zip(tparts, rest, strict=True)):
                return vehicle, t, service[0]
    return None
