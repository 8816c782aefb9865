"""`contractflight status`: a live, refreshing table of every node's health and liveliness.

Columns: service, alive (liveliness token), state, age of its last Health [s], uptime [s],
CPU [s], messages in/out per second, drops, decode errors, flags and last error.
``--once`` collects for ``--wait`` seconds, prints one table and exits (for scripts);
``--json`` prints the rows as JSON (one document with ``--once``, else one line per
refresh); ``--all-vehicles`` shows every vehicle on the network (a fleet), one row per
vehicle and service. Exit codes: 0; 2 a bad stack file or Zenoh config.
"""
from __future__ import annotations

import argparse
import logging
import sys
import threading
import time

import msgspec
import zenoh

from schemas.codec import DecodeError, codec_for
from schemas.messages import Health
from services.runtime.node_cli import add_common_arguments, install_signal_handlers, session_or_exit, stack_or_exit

log = logging.getLogger(__name__)
_codec = codec_for(Health)


class StatusRow(msgspec.Struct, kw_only=True):
    """One node. age_s: since its last Health [s]; in_hz / out_hz: messages per second;
    state "" and alive False: a token seen without Health yet, or Health without a token."""

    vehicle: str
    service: str
    alive: bool
    state: str = ""
    age_s: float | None = None
    uptime_s: float = 0.0
    cpu_s: float = 0.0
    in_hz: float = 0.0
    out_hz: float = 0.0
    drops: int = 0
    decode_errors: int = 0
    flags: list[str] = []
    last_error: str = ""


Key = tuple[str, str]   # (vehicle, service)


def status_rows(health: dict[Key, tuple[float, Health]], alive: set[Key], now: float) -> list[StatusRow]:
    """One row per (vehicle, service) seen alive or reporting, sorted."""
    rows = []
    for vehicle, service in sorted(set(health) | alive):
        row = StatusRow(vehicle=vehicle, service=service, alive=(vehicle, service) in alive)
        t, h = health.get((vehicle, service), (None, None))
        if h is not None and t is not None:
            row.state, row.age_s, row.uptime_s, row.cpu_s = h.state, round(now - t, 3), h.uptime_s, h.cpu_s
            row.in_hz = round(sum(s.rate_hz for s in h.topics if s.direction == "in"), 2)
            row.out_hz = round(sum(s.rate_hz for s in h.topics if s.direction == "out"), 2)
            row.drops, row.decode_errors, row.flags, row.last_error = h.drops, h.decode_errors, h.flags, h.last_error
        rows.append(row)
    return rows


def render_table(rows: list[StatusRow], with_vehicle: bool = False) -> str:
    """The status table as text."""
    lead = f"{'vehicle':<8} " if with_vehicle else ""
    head = f"{lead}{'service':<12} {'alive':<5} {'state':<9} {'age':>5} {'up':>7} {'cpu':>6} " \
           f"{'in/s':>7} {'out/s':>7} {'drops':>6} {'decerr':>6}  flags / last error"
    out = [head, "-" * len(head)]
    for r in rows:
        v = f"{r.vehicle:<8} " if with_vehicle else ""
        if r.age_s is None:
            out.append(f"{v}{r.service:<12} {'yes' if r.alive else 'NO':<5} (no health yet)")
            continue
        note = ",".join(r.flags) + (f" {r.last_error}" if r.last_error else "")
        out.append(f"{v}{r.service:<12} {'yes' if r.alive else 'NO':<5} {r.state:<9} {r.age_s:>5.1f} "
                   f"{r.uptime_s:>7.1f} {r.cpu_s:>6.2f} {r.in_hz:>7.1f} {r.out_hz:>7.1f} {r.drops:>6} "
                   f"{r.decode_errors:>6}  {note}")
    if not rows:
        out.append("(no node seen yet)")
    return "\n".join(out)


class _Watch:
    """Health and liveliness tokens of one vehicle or of every one (``*``)."""

    def __init__(self, session: zenoh.Session, vehicle: str) -> None:
        self.health: dict[Key, tuple[float, Health]] = {}
        self.alive: set[Key] = set()
        self._lock = threading.Lock()
        self._subs = [session.declare_subscriber(f"cf/{vehicle}/health/*", self._on_health),
                      session.liveliness().declare_subscriber(f"cf/{vehicle}/alive/*", self._on_token, history=True)]

    def _on_health(self, sample: zenoh.Sample) -> None:
        try:
            h = _codec.decode(sample.payload.to_bytes())
        except DecodeError:
            return
        with self._lock:
            self.health[(str(sample.key_expr).split("/")[1], h.service)] = (time.monotonic(), h)

    def _on_token(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        with self._lock:
            (self.alive.add if sample.kind == zenoh.SampleKind.PUT else self.alive.discard)((parts[1], parts[-1]))

    def rows(self) -> list[StatusRow]:
        with self._lock:
            return status_rows(dict(self.health), set(self.alive), time.monotonic())

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight status", description=__doc__.splitlines()[0],
                                epilog="exit codes: 0 done; 2 bad stack file or Zenoh config")
    p.add_argument("--once", action="store_true", help="print one table and exit")
    p.add_argument("--wait", type=float, default=2.5, help="with --once: seconds to collect [s]")
    p.add_argument("--period", type=float, default=1.0, help="refresh period [s]")
    p.add_argument("--json", action="store_true", help="rows as JSON (with --once: one document)")
    p.add_argument("--all-vehicles", action="store_true", help="every vehicle on the network, not just --vehicle")
    add_common_arguments(p)
    args = p.parse_args(argv)
    stack = stack_or_exit(args)
    stop = threading.Event()
    install_signal_handlers(stop.set)
    many = args.all_vehicles

    def show(rows: list[StatusRow], clear: bool) -> None:
        if args.json:
            print(msgspec.json.encode(rows).decode(), flush=True)
            return
        title = "all vehicles" if many else f"vehicle {stack.vehicle}"
        print(("\x1b[2J\x1b[H" if clear else "") + f"{title}  {time.strftime('%H:%M:%S')}\n"
              f"{render_table(rows, many)}\n", flush=True)

    with session_or_exit(stack.zenoh) as session:
        watch = _Watch(session, "*" if many else stack.vehicle)
        if args.once:
            stop.wait(args.wait)
            rows = watch.rows()
            print(msgspec.json.encode(rows).decode() if args.json else render_table(rows, many))
        else:
            while not stop.wait(args.period):
                show(watch.rows(), sys.stdout.isatty() and not args.json)
        watch.close()
    return 0
