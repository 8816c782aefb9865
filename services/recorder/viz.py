"""`contractflight viz`: the live bus in Foxglove. A foxglove-sdk WebSocket server (bound to
127.0.0.1:8765 by default: loopback only, give ``--host`` to expose it) whose channels are
the recording's channels (services/recorder/channel_form.py): every key of the vehicle as
JSON with its Struct's JSON Schema, plus the poses, frames and camera images on Foxglove's
well-known schemas. In Foxglove: "Open connection", Foxglove WebSocket, ws://127.0.0.1:8765.

Needs the ``viz`` extra (``pip install contractflight[viz]``: foxglove-sdk).
"""
from __future__ import annotations

import argparse
import time
from typing import Annotated, Any

import msgspec
from msgspec import Meta

from schemas.messages import Message
from services.recorder.channel_form import ChannelEncoder
from services.recorder.node import add_selection_arguments, tap_selected
from services.recorder.stack_metadata import reference_of, stack_metadata
from services.runtime.node import Node, run_node


class VizConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """host, port: where the WebSocket server listens (loopback by default). topics: as the
    recorder's (empty: every key of the vehicle). foxglove / images: the well-known views,
    camera images among them."""

    host: str = "127.0.0.1"
    port: Annotated[int, Meta(ge=0, le=65535)] = 8765
    topics: list[str] = []
    foxglove: bool = True
    images: bool = True


class VizNode(Node):
    """Serve the live bus to Foxglove over its WebSocket protocol."""

    service = "viz"
    config_type = VizConfig

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--host", help="address to listen on (default 127.0.0.1: this machine only)")
        parser.add_argument("--port", type=int, help="TCP port (default 8765)")
        add_selection_arguments(parser, "serve")

    def setup(self) -> None:
        try:
            import foxglove
        except ImportError:
            raise SystemExit("contractflight viz needs foxglove-sdk: pip install 'contractflight[viz]'") from None
        a, cfg = self.args, self.config
        host = getattr(a, "host", None) or cfg.host
        port = cfg.port if getattr(a, "port", None) is None else a.port
        self._fox = foxglove
        self.server = foxglove.start_server(name=f"contractflight {self.vehicle}", host=host, port=port)
        reference = reference_of(stack_metadata(self.stack, getattr(a, "stack", None)))
        self.encoder = ChannelEncoder(cfg.foxglove, cfg.images and not getattr(a, "no_images", False), reference)
        self.channels: dict[str, Any] = {}
        tap_selected(self, getattr(a, "topics", None) or cfg.topics, self._on_message)
        self.log.info("Foxglove WebSocket server on ws://%s:%d", host, self.server.port)

    def _on_message(self, key: str, msg: Message) -> None:
        now = time.time_ns()   # the live view's timeline: wall time, as Foxglove shows it
        for c in self.encoder.encode(key, msg):
            ch = self.channels.get(c.topic)
            if ch is None:
                schema = self._fox.Schema(name=c.schema_name, encoding="jsonschema", data=c.schema)
                ch = self.channels[c.topic] = self._fox.Channel(c.topic, schema=schema, message_encoding="json",
                                                                metadata=c.metadata)
            ch.log(c.data, log_time=now)

    def teardown(self) -> None:
        for ch in self.channels.values():
            ch.close()
        self.server.stop()


def main(argv: list[str]) -> int:
    return run_node(VizNode, argv)
