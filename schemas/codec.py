"""One MessagePack encoder and one decoder per message type, made once (DESIGN.md §4)."""
from __future__ import annotations

from typing import Generic, TypeVar

import msgspec

from schemas.messages import ALL_MESSAGES, Message

M = TypeVar("M", bound=Message)

_ENCODER = msgspec.msgpack.Encoder()


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type."""


class Codec(Generic[M]):
    """Encoder/decoder pair of one message type. ``decode`` raises only DecodeError."""

    __slots__ = ("type", "_decoder")

    def __init__(self, msg_type: type[M]) -> None:
        self.type = msg_type
        self._decoder = msgspec.msgpack.Decoder(msg_type)

    def encode(self, msg: M) -> bytes:
        if type(msg) is not self.type:
            raise TypeError(f"codec for {self.type.__name__} given {type(msg).__name__}")
        return _ENCODER.encode(msg)

    def decode(self, payload: bytes | bytearray | memoryview) -> M:
        try:
            return self._decoder.decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError, ValueError, TypeError, OverflowError) as e:
            raise DecodeError(f"{self.type.__name__}: {e}") from None


_CODECS: dict[type, Codec] = {t: Codec(t) for t in ALL_MESSAGES}


def codec_for(msg_type: type[M]) -> Codec[M]:
    """The one codec of a registered message type."""
    try:
        return _CODECS[msg_type]
    except KeyError:
        raise KeyError(f"{msg_type!r} is not a registered message type") from None
