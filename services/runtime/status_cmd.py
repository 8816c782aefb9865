"""`contractflight status`: a live, refreshing table of every node's health and liveliness.

Columns: service, alive (liveliness token), state, age of its last Health [s], uptime [s],
CPU [s], messages in/out per second, drops, decode errors, flags and last error.
``--once`` collects for ``--wait`` seconds, prints one table and exits (for scripts).
"""
from __future__ import annotations

import argparse
import logging
import sys
import threading
import time

from schemas.codec import DecodeError, codec_for
from schemas.messages import Health
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.node_cli import add_common_arguments, install_signal_handlers, session_or_exit, stack_or_exit

log = logging.getLogger(__name__)
_codec = codec_for(Health)


def render_table(health: dict[str, tuple[float, Health]], alive: set[str], now: float) -> str:
    """The status table as text (one row per service seen alive or reporting)."""
    head = f"{'service':<12} {'alive':<5} {'state':<9} {'age':>5} {'up':>7} {'cpu':>6} " \
           f"{'in/s':>7} {'out/s':>7} {'drops':>6} {'decerr':>6}  flags / last error"
    rows = [head, "-" * len(head)]
    for name in sorted(set(health) | alive):
        t, h = health.get(name, (None, None))
        if h is None or t is None:
            rows.append(f"{name:<12} {'yes':<5} {'(no health yet)'}")
            continue
        rin = sum(s.rate_hz for s in h.topics if s.direction == "in")
        rout = sum(s.rate_hz for s in h.topics if s.direction == "out")
        note = ",".join(h.flags) + (f" {h.last_error}" if h.last_error else "")
        rows.append(f"{name:<12} {'yes' if name in alive else 'NO':<5} {h.state:<9} {now - t:>5.1f} "
                    f"{h.uptime_s:>7.1f} {h.cpu_s:>6.2f} {rin:>7.1f} {rout:>7.1f} {h.drops:>6} "
                    f"{h.decode_errors:>6}  {note}")
    if len(rows) == 2:
        rows.append("(no node seen yet)")
    return "\n".join(rows)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight status", description=__doc__.splitlines()[0])
    p.add_argument("--once", action="store_true", help="print one table and exit")
    p.add_argument("--wait", type=float, default=2.5, help="with --once: seconds to collect [s]")
    p.add_argument("--period", type=float, default=1.0, help="refresh period [s]")
    add_common_arguments(p)
    args = p.parse_args(argv)
    stack = stack_or_exit(args)
    stop = threading.Event()
    install_signal_handlers(stop.set)
    health: dict[str, tuple[float, Health]] = {}

    def on_health(sample) -> None:
        try:
            h = _codec.decode(sample.payload.to_bytes())
        except DecodeError:
            return
        health[h.service] = (time.monotonic(), h)

    with session_or_exit(stack.zenoh) as session:
        sub = session.declare_subscriber(f"cf/{stack.vehicle}/health/*", on_health)
        watcher = LivelinessWatcher(session, stack.vehicle)
        if args.once:
            stop.wait(args.wait)
            print(render_table(dict(health), watcher.alive(), time.monotonic()))
        else:
            tty = sys.stdout.isatty()
            while not stop.wait(args.period):
                table = render_table(dict(health), watcher.alive(), time.monotonic())
                print(("\x1b[2J\x1b[H" if tty else "") + f"vehicle {stack.vehicle}  "
                      f"{time.strftime('%H:%M:%S')}\n{table}\n", flush=True)
        watcher.close()
        sub.undeclare()
    return 0
