"""`contractflight demo`: what `make demo` runs: checks the bus between real processes
and prints its figures, then flies the SITL demo when the flying stack is installed."""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from services.runtime.selfcheck import format_figures, run_selfcheck

log = logging.getLogger(__name__)

#: the demo flight, run after the bus check: module with ``main(argv) -> int``
FLIGHT_MODULE = "services.experiment.demo_flight"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight demo", description=__doc__.splitlines()[0])
    p.add_argument("--no-flight", action="store_true", help="only the bus self-check")
    args, rest = p.parse_known_args(argv)
    for name in ("services.runtime.liveliness", "services.sim"):
        logging.getLogger(name).setLevel(logging.WARNING)
    print("contractflight demo: 1) bus self-check between two processes (peer to peer, then "
          "through a router)", flush=True)
    ok = True
    for via in ("peer", "router"):
        f = run_selfcheck(via, n_ping=1000, n_frames=200, frame_rate_hz=100.0)
        print("  " + format_figures(f), flush=True)
        ok &= f.rtt_n > 0 and f.rtt_lost == 0 and f.frames_received > 0
    if args.no_flight:
        return 0 if ok else 1
    try:
        flight = importlib.import_module(FLIGHT_MODULE)
    except ModuleNotFoundError:
        print("  (the demo flight is not part of this installation yet: bus check only)")
        return 0 if ok else 1
    print("contractflight demo: 2) SITL flight", flush=True)
    return int(flight.main(rest) or 0) or (0 if ok else 1)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
