"""`contractflight router`: a Zenoh router in this process (zenohd is not on PyPI).

Services on the companion computer connect to it (default tcp/127.0.0.1:7447); a ground
station or another vehicle connects to its other endpoints. Runs until SIGINT/SIGTERM.
"""
from __future__ import annotations

import argparse
import logging
import os
import threading

from schemas.stack import StackError, ZenohConfig, load_stack
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.node_cli import install_signal_handlers, session_or_exit

log = logging.getLogger(__name__)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight router", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="endpoint to listen on, repeatable (default tcp/127.0.0.1:7447)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="other routers to connect to (repeatable)")
    p.add_argument("--stack", metavar="FILE", help="take listen/connect from this stack file's [zenoh]")
    p.add_argument("--vehicle", default="v1", help="vehicle whose liveliness tokens are logged")
    p.add_argument("--multicast-scouting", action="store_true", help="enable multicast scouting")
    args = p.parse_args(argv)
    try:
        base = load_stack(args.stack).zenoh if args.stack else ZenohConfig()
    except StackError as e:
        log.error("%s", e)
        return 2
    cfg = ZenohConfig(mode="router", listen=args.listen or base.listen or ["tcp/127.0.0.1:7447"],
                      connect=args.connect or base.connect,
                      multicast_scouting=args.multicast_scouting, config_file=base.config_file)
    stop = threading.Event()
    install_signal_handlers(stop.set)
    with session_or_exit(cfg) as session:
        watcher = LivelinessWatcher(session, args.vehicle)
        where = f"ZENOH_CONFIG={os.environ['ZENOH_CONFIG']}" if os.environ.get("ZENOH_CONFIG") \
            else " ".join(cfg.listen)
        log.info("router %s listening on %s", session.zid(), where)
        print(f"router ready: {where}", flush=True)
        while not stop.wait(0.1):
            pass
        watcher.close()
    log.info("router stopped")
    return 0
