"""The JSON form of a bus message: what a recording's channel carries (MCAP message
encoding ``json``, schema encoding ``jsonschema``), readable by Foxglove as is.

The bus's Structs are ``array_like`` (MessagePack arrays); JSON viewers need field names,
so each message type gets an *object form*: the same fields, types and constraints as a
keyword Struct (``object_type``), whose ``msgspec.json.schema`` is the channel's schema.
JSON has no NaN or infinity: such a float is written as ``null`` (the schema allows
it) and read back as NaN.
"""
from __future__ import annotations

import functools
import math
import operator
from typing import Annotated, Any, Union, get_args, get_origin  # noqa: UP035 (Union: get_origin's value)

import msgspec

from schemas.messages import ALL_MESSAGES

#: schema name prefix of the project's own channels ("contractflight.AttitudeSetpoint")
SCHEMA_PREFIX = "contractflight."
TYPES: dict[str, type] = {t.__name__: t for t in ALL_MESSAGES}
_ENC = msgspec.json.Encoder()


def _nullable_floats(tp: Any) -> Any:
    """``tp`` with every float allowed to be null and every nested Struct in object form."""
    if tp is float:
        return float | None
    if isinstance(tp, type) and issubclass(tp, msgspec.Struct):
        return object_type(tp)
    origin, args = get_origin(tp), get_args(tp)
    if origin is Annotated:
        inner = _nullable_floats(args[0])
        if inner is args[0]:
            return tp
        # a bounded float's JSON form is the number or null (the bound applies on the bus)
        return inner if args[0] is float else Annotated[(inner, *tp.__metadata__)]
    if origin is list:
        return list[_nullable_floats(args[0])]  # type: ignore[misc]
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple[_nullable_floats(args[0]), ...]  # type: ignore[misc]
        return tuple[tuple(_nullable_floats(a) for a in args)]  # type: ignore[misc]
    if origin is Union:
        return functools.reduce(operator.or_, (_nullable_floats(a) for a in args))
    return tp


@functools.cache
def object_type(struct: Any) -> Any:
    """The keyword (JSON object) form of an array_like Struct: same names, types, defaults."""
    fields: list[tuple[Any, ...]] = []
    for f in msgspec.structs.fields(struct):
        tp = _nullable_floats(f.type)
        if f.default is not msgspec.NODEFAULT:
            fields.append((f.name, tp, f.default))
        elif f.default_factory is not msgspec.NODEFAULT:
            fields.append((f.name, tp, msgspec.field(default_factory=f.default_factory)))
        else:
            fields.append((f.name, tp))
    return msgspec.defstruct(struct.__name__, fields, kw_only=True, module=__name__,
                             forbid_unknown_fields=False)


def json_schema(struct: type) -> bytes:
    """The channel schema of a message type: JSON Schema of its object form (made once)."""
    schema = _SCHEMAS.get(struct)
    if schema is None:
        schema = _SCHEMAS[struct] = _ENC.encode(inline_root(msgspec.json.schema(object_type(struct))))
    return schema


_SCHEMAS: dict[type, bytes] = {}


def inline_root(schema: dict) -> dict:
    """msgspec's ``{"$ref": "#/$defs/X", "$defs": ...}`` with the root definition inlined
    (Foxglove and most validators want the object at the top)."""
    defs = schema.get("$defs", {})
    ref = schema.get("$ref", "")
    if not ref.startswith("#/$defs/"):
        return schema
    root = dict(defs[ref.rsplit("/", 1)[1]])
    if len(defs) > 1:
        root["$defs"] = defs
    return root


def encode(msg: msgspec.Struct) -> bytes:
    """A message in JSON form (object keys; NaN and infinities as null)."""
    return _ENC.encode(msgspec.convert(msg, object_type(type(msg)), from_attributes=True))


def _nan_for_null(obj: Any) -> Any:
    if obj is None:
        return math.nan
    if isinstance(obj, dict):
        return {k: _nan_for_null(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_nan_for_null(v) for v in obj]
    return obj


def decode(struct: type, data: bytes | memoryview) -> Any:
    """The message of type ``struct`` from its JSON form (null -> NaN; the bus's Structs
    have no optional fields). Raises msgspec.ValidationError / DecodeError."""
    plain = _nan_for_null(msgspec.json.decode(data))
    obj: Any = msgspec.convert(plain, object_type(struct))
    return msgspec.convert(obj, struct, from_attributes=True)
