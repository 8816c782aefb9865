"""What one bus message becomes on the recording's (and the live view's) channels: its
own JSON channel, and its Foxglove well-known views (services/recorder/foxglove_form.py)
with the one static ``enu -> ned`` transform before the first view. Shared by the MCAP
writer and the Foxglove WebSocket server, so a file and the live view show the same."""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import msgspec

from schemas.messages import ControllerStatus, Message
from services.mpc.phases import TAKEOFF_FLAG
from services.recorder import foxglove_form, json_form


class ChannelMessage(NamedTuple):
    """topic: channel name (the bus key, or ``foxglove/<vehicle>/...``); schema_name and
    schema (JSON Schema bytes); data: the JSON message; metadata of the channel."""

    topic: str
    schema_name: str
    schema: bytes
    data: bytes
    metadata: dict[str, str]


class ChannelEncoder:
    """Bus messages to channel messages. foxglove: also the views; images: camera images in
    them; reference(t_s) -> [p, v]: the MPC's reference trajectory, drawn from the first
    frame the MPC flies on it (its ControllerStatus without the take-off flag) as
    ``foxglove/<vehicle>/reference/pose``."""

    def __init__(self, foxglove: bool = True, images: bool = True,
                 reference: Callable[[float], Any] | None = None) -> None:
        self.foxglove, self.images, self.reference = foxglove, images, reference
        self._static_done: set[str] = set()
        self._reference_t0: dict[str, int] = {}

    def encode(self, key: str, msg: Message) -> list[ChannelMessage]:
        t = type(msg)
        out = [ChannelMessage(key, json_form.SCHEMA_PREFIX + t.__name__, json_form.json_schema(t),
                              json_form.encode(msg), {"type": t.__name__, "key": key})]
        if not self.foxglove:
            return out
        _, vehicle, suffix = key.split("/", 2)
        views = foxglove_form.derived(suffix, msg, self.images) + self._reference_view(vehicle, msg)
        if views and vehicle not in self._static_done:
            self._static_done.add(vehicle)
            views = [("tf_static", foxglove_form.static_frames(msg.stamp_ns)), *views]
        for sub, view in views:
            vt = type(view)
            out.append(ChannelMessage(f"foxglove/{vehicle}/{sub}", foxglove_form.schema_name(vt),
                                      foxglove_form.json_schema(vt), msgspec.json.encode(view), {"from": key}))
        return out

    def _reference_view(self, vehicle: str, msg: Message) -> list[tuple[str, Any]]:
        if self.reference is None or not isinstance(msg, ControllerStatus) or TAKEOFF_FLAG in msg.flags:
            return []
        t0 = self._reference_t0.setdefault(vehicle, msg.stamp_ns)
        position = self.reference((msg.stamp_ns - t0) / 1e9)
        return [("reference/pose", foxglove_form.reference_pose(msg.stamp_ns, position))]
