"""`contractflight echo KEY`: print live messages of any registered topic, decoded.

KEY is a topic suffix (``state/estimate``, ``health/mpc``, ``health/*``) or a full key
(``cf/v1/vo/estimate``). Like ``ros2 topic echo``: one line per message (large byte
fields are summarised), ``--count N`` to stop after N, ``--json`` for JSON lines
(``{"key", "type", "msg"}``). ``--all-vehicles`` (or a full key ``cf/*/...``) echoes the
topic of every vehicle on the network. Exit codes: 0; 2 a key that matches no registered
topic, or a bad stack file or Zenoh config.
"""
from __future__ import annotations

import argparse
import logging
import sys
import threading

import msgspec

from schemas.codec import DecodeError, codec_for
from schemas.messages import Message
from schemas.topics import TOPICS, match_key
from services.runtime.node_cli import add_common_arguments, install_signal_handlers, session_or_exit, stack_or_exit

log = logging.getLogger(__name__)


def _summarise(obj):
    """Plain data for printing: Structs as dicts by field name, bytes as their size."""
    if isinstance(obj, msgspec.Struct):
        return {f: _summarise(getattr(obj, f)) for f in obj.__struct_fields__}
    if isinstance(obj, tuple):
        return _summarise(list(obj))
    if isinstance(obj, float) and obj != obj:
        return "NaN"
    if isinstance(obj, (bytes, bytearray)):
        return f"<{len(obj)} bytes>"
    if isinstance(obj, dict):
        return {k: _summarise(v) for k, v in obj.items()}
    if isinstance(obj, list) and len(obj) > 12:
        return [_summarise(v) for v in obj[:12]] + [f"... {len(obj)} items"]
    if isinstance(obj, list):
        return [_summarise(v) for v in obj]
    return obj


def format_message(key: str, msg, as_json: bool) -> str:
    body = _summarise(msg)
    if as_json:
        return msgspec.json.encode({"key": key, "type": type(msg).__name__, "msg": body}).decode()
    fields = " ".join(f"{k}={v}" for k, v in body.items())
    return f"{key} {type(msg).__name__} {fields}"


def full_key(key: str, vehicle: str) -> str:
    if key.startswith("cf/"):
        return key
    return f"cf/{vehicle}/{key}"


def main(argv: list[str]) -> int:
    suffixes = ", ".join(t.suffix for t in TOPICS)
    p = argparse.ArgumentParser(prog="contractflight echo", description=__doc__.splitlines()[0],
                                epilog=f"topics: {suffixes}. exit codes: 0 done; 2 unknown topic, bad stack or config")
    p.add_argument("key", help="topic suffix or full key expression (wildcards allowed)")
    p.add_argument("--count", type=int, default=0, help="exit after N messages (0 = forever)")
    p.add_argument("--json", action="store_true", help="print JSON lines")
    p.add_argument("--all-vehicles", action="store_true", help="the topic of every vehicle (cf/*/KEY)")
    add_common_arguments(p)
    args = p.parse_args(argv)
    stack = stack_or_exit(args)
    key = full_key(args.key, "*" if args.all_vehicles else stack.vehicle)
    if match_key(key.replace("*", "x")) is None:
        print(f"echo: {args.key!r} matches no registered topic; known: {suffixes}", file=sys.stderr)
        return 2
    done = threading.Event()
    install_signal_handlers(done.set)
    seen = [0]
    lock = threading.Lock()

    def on_sample(sample) -> None:
        k = str(sample.key_expr)
        parsed = match_key(k)
        if parsed is None:
            return
        try:
            msg: Message = codec_for(parsed[1].type).decode(sample.payload.to_bytes())
        except DecodeError as e:
            print(f"{k} <undecodable: {e}>", flush=True)
            return
        with lock:
            if done.is_set():
                return
            try:
                print(format_message(k, msg, args.json), flush=True)
            except (ValueError, TypeError, OSError) as e:  # e.g. inf in --json, closed pipe
                print(f"{k} <unprintable: {e}>", flush=True)
            seen[0] += 1
            if args.count and seen[0] >= args.count:
                done.set()

    with session_or_exit(stack.zenoh) as session:
        sub = session.declare_subscriber(key, on_sample)
        while not done.wait(0.1):
            pass
        sub.undeclare()
    return 0
