"""Reading TOML files into msgspec Structs with errors that name file, field and value."""
from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any, TypeVar

import msgspec

from schemas.resources import resolve

S = TypeVar("S")


def read_toml(path: str | Path, error: type[ValueError], what: str = "file") -> dict:
    """Parse a TOML file; a missing or malformed file raises ``error`` naming it
    (``what`` says what kind of file was expected). ``path`` is resolved by
    schemas.resources: an existing path wins, else ``deploy/...`` is the shipped copy."""
    path = resolve(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise error(f"{path}: is a directory, not a {what}") from None
    except UnicodeDecodeError as e:
        raise error(f"{path}: not a text (UTF-8) {what}: byte {e.start}: {e.reason}") from None
    except OSError as e:
        raise error(f"{path}: cannot read the {what}: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {e}") from None


def describe(message: str, data: object) -> str:
    """msgspec says '... - at `$.modes[0].delta_s`'; lead with the field and its value."""
    if " - at `$." not in message:
        return message
    text, path = message.rsplit(" - at `$.", 1)
    path = path.rstrip("`")
    value: Any = data  # walked through nested dicts and lists
    for part in re.findall(r"[^.\[\]]+", path):
        try:
            value = value[int(part)] if isinstance(value, list) else value[part]
        except (KeyError, IndexError, ValueError, TypeError):
            return f"{path}: {text}"
    return f"{path} = {value!r}: {text}"


def convert(data: object, struct: type[S], origin: str, error: type[ValueError]) -> S:
    """msgspec.convert with an ``error`` naming origin, field and value."""
    try:
        return msgspec.convert(data, struct)
    except msgspec.ValidationError as e:
        raise error(f"{origin}: {describe(str(e), data)}") from None
