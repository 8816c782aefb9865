"""Foxglove's well-known schemas in JSON form, and which bus messages a recording (or the
live view) also shows on them, so Foxglove draws the vehicle, its estimate and the camera
image with no set-up.

The Structs mirror the foxglove-sdk types of the same name (``foxglove.messages``),
field by field (tests/recorder/test_foxglove_form.py builds the SDK's objects from
them); Foxglove reads them as JSON channels whose schema is named ``foxglove.<Type>``.

Frames: ``ned`` is the world frame of the bus (local NED); ``enu`` its z-up view (what
Foxglove's 3D panel expects as the display frame), related by one static transform;
``base_link`` is the true body FRD, ``estimate`` the fused estimate's position.
"""
from __future__ import annotations

import math
from typing import Any

import msgspec

from schemas import messages as m
from services.recorder.json_form import inline_root

_ENC = msgspec.json.Encoder()


class Time(msgspec.Struct, kw_only=True):
    """foxglove Timestamp: sec + nsec."""

    sec: int
    nsec: int


class Vector3(msgspec.Struct, kw_only=True):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


class Quaternion(msgspec.Struct, kw_only=True):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0


class Pose(msgspec.Struct, kw_only=True):
    position: Vector3
    orientation: Quaternion


class PoseInFrame(msgspec.Struct, kw_only=True):
    """A timestamped pose in a frame (foxglove.PoseInFrame)."""

    timestamp: Time
    frame_id: str
    pose: Pose


class FrameTransform(msgspec.Struct, kw_only=True):
    """Position and orientation of child_frame_id in parent_frame_id (foxglove.FrameTransform)."""

    timestamp: Time
    parent_frame_id: str
    child_frame_id: str
    translation: Vector3
    rotation: Quaternion


class RawImage(msgspec.Struct, kw_only=True):
    """An uncompressed image (foxglove.RawImage); data base64 in JSON."""

    timestamp: Time
    frame_id: str
    width: int
    height: int
    encoding: str
    step: int
    data: bytes


class Color(msgspec.Struct, kw_only=True):
    r: float = 1.0
    g: float = 1.0
    b: float = 1.0
    a: float = 1.0


class Duration(msgspec.Struct, kw_only=True):
    sec: int = 0
    nsec: int = 0


class TextPrimitive(msgspec.Struct, kw_only=True):
    pose: Pose
    billboard: bool = True
    font_size: float = 14.0
    scale_invariant: bool = True
    color: Color = msgspec.field(default_factory=Color)
    text: str = ""


class SceneEntity(msgspec.Struct, kw_only=True):
    """One entity of a scene; only texts are used here (the other primitive lists empty)."""

    timestamp: Time
    frame_id: str
    id: str
    lifetime: Duration = msgspec.field(default_factory=Duration)
    frame_locked: bool = True
    metadata: list[Any] = []
    arrows: list[Any] = []
    cubes: list[Any] = []
    spheres: list[Any] = []
    cylinders: list[Any] = []
    lines: list[Any] = []
    triangles: list[Any] = []
    texts: list[TextPrimitive] = []
    models: list[Any] = []


class SceneUpdate(msgspec.Struct, kw_only=True):
    """Entities to show in the 3D panel (foxglove.SceneUpdate)."""

    deletions: list[Any] = []
    entities: list[SceneEntity] = []


WELL_KNOWN: tuple[type, ...] = (PoseInFrame, FrameTransform, RawImage, SceneUpdate)
#: where the mode label floats, in base_link (FRD: -z is up) [m]
LABEL_OFFSET_M = Vector3(x=0.0, y=0.0, z=-0.3)
#: rotation NED -> ENU as seen from enu: x_enu = y_ned, y_enu = x_ned, z_enu = -z_ned
Q_ENU_NED = Quaternion(x=math.sqrt(0.5), y=math.sqrt(0.5), z=0.0, w=0.0)


def schema_name(struct: type) -> str:
    return f"foxglove.{struct.__name__}"


def json_schema(struct: type) -> bytes:
    """JSON Schema of a well-known type's JSON form (its root object inlined; made once)."""
    if struct not in _SCHEMAS:
        schema = inline_root(msgspec.json.schema(struct))
        schema["title"] = schema_name(struct)
        _SCHEMAS[struct] = _ENC.encode(schema)
    return _SCHEMAS[struct]


_SCHEMAS: dict[type, bytes] = {}


def time_of(stamp_ns: int) -> Time:
    return Time(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)


def _quat(q_wxyz: tuple[float, float, float, float]) -> Quaternion:
    w, x, y, z = q_wxyz
    return Quaternion(x=x, y=y, z=z, w=w)


def _vec(v: tuple[float, float, float]) -> Vector3:
    return Vector3(x=v[0], y=v[1], z=v[2])


def static_frames(stamp_ns: int) -> FrameTransform:
    """enu -> ned, the one static transform of a recording."""
    return FrameTransform(timestamp=time_of(stamp_ns), parent_frame_id="enu", child_frame_id="ned",
                          translation=Vector3(), rotation=Q_ENU_NED)


def reference_pose(stamp_ns: int, position_ned_m: Any) -> PoseInFrame:
    """The MPC's reference position at ``stamp_ns`` as a pose in ``ned``."""
    return PoseInFrame(timestamp=time_of(stamp_ns), frame_id="ned",
                       pose=Pose(position=Vector3(x=float(position_ned_m[0]), y=float(position_ned_m[1]),
                                                  z=float(position_ned_m[2])), orientation=Quaternion()))


def derived(suffix: str, msg: m.Message, images: bool = True) -> list[tuple[str, Any]]:
    """(channel suffix, well-known message) shown for one bus message: the true body frame
    and pose from ``sim/truth``, the estimate's pose from ``state/estimate`` and ``vo/estimate``,
    the contract mode the MPC chose as a label on the vehicle from ``vo/contract``, camera
    images from ``camera/frame`` and ``sim/camera`` (when ``images``)."""
    t = time_of(msg.stamp_ns)
    if isinstance(msg, m.GroundTruth):
        pose = Pose(position=_vec(msg.position_ned_m), orientation=_quat(msg.q_wxyz))
        return [("tf", FrameTransform(timestamp=t, parent_frame_id="ned", child_frame_id="base_link",
                                      translation=pose.position, rotation=pose.orientation)),
                ("truth/pose", PoseInFrame(timestamp=t, frame_id="ned", pose=pose))]
    if isinstance(msg, (m.StateEstimate, m.VoEstimate)) and suffix in ("state/estimate", "vo/estimate"):
        pose = Pose(position=_vec(msg.position_ned_m), orientation=Quaternion())
        return [(f"{suffix}/pose", PoseInFrame(timestamp=t, frame_id="ned", pose=pose))]
    if isinstance(msg, m.Contract):
        label = f"mode {msg.mode_id}: delta {msg.delta_s * 1e3:.1f} ms, eps {msg.epsilon_m * 1e2:.1f} cm"
        text = TextPrimitive(pose=Pose(position=LABEL_OFFSET_M, orientation=Quaternion()), text=label)
        return [("mode", SceneUpdate(entities=[SceneEntity(timestamp=t, frame_id="base_link", id="mode",
                                                           texts=[text])]))]
    if isinstance(msg, m.CameraFrame) and images:
        return [(f"{suffix}/image", RawImage(timestamp=t, frame_id=f"camera_{msg.camera_id}", width=msg.width,
                                             height=msg.height, encoding=msg.encoding, step=msg.step,
                                             data=msg.data))]
    return []
