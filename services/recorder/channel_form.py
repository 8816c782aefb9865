"""What one bus message becomes on the recording's (and the live view's) channels: its
own JSON channel, and its Foxglove well-known views (services/recorder/foxglove_form.py)
with the one static ``enu -> ned`` transform before the first view. Shared by the MCAP
writer and the Foxglove WebSocket server, so a file and the live view show the same."""
from __future__ import annotations

from typing import NamedTuple

import msgspec

from schemas.messages import Message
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
    """Bus messages to channel messages. foxglove: also the views; images: camera images in them."""

    def __init__(self, foxglove: bool = True, images: bool = True) -> None:
        self.foxglove, self.images = foxglove, images
        self._static_done: set[str] = set()

    def encode(self, key: str, msg: Message) -> list[ChannelMessage]:
        t = type(msg)
        out = [ChannelMessage(key, json_form.SCHEMA_PREFIX + t.__name__, json_form.json_schema(t),
                              json_form.encode(msg), {"type": t.__name__, "key": key})]
        if not self.foxglove:
            return out
        _, vehicle, suffix = key.split("/", 2)
        views = foxglove_form.derived(suffix, msg, self.images)
        if views and vehicle not in self._static_done:
            self._static_done.add(vehicle)
            views = [("tf_static", foxglove_form.static_frames(msg.stamp_ns)), *views]
        for sub, view in views:
            vt = type(view)
            out.append(ChannelMessage(f"foxglove/{vehicle}/{sub}", foxglove_form.schema_name(vt),
                                      foxglove_form.json_schema(vt), msgspec.json.encode(view), {"from": key}))
        return out
