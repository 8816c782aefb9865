"""`contractflight router`: a Zenoh router in this process (zenohd is not on PyPI).

Services on the companion computer connect to it (default tcp/127.0.0.1:7447); a ground
station or another vehicle connects to its other endpoints. It declares the liveliness
token ``cf/<vehicle>/alive/router`` and publishes Health as ``router``, so `status` and
the launcher show it like any service. Runs until SIGINT/SIGTERM.
"""
from __future__ import annotations

import argparse
import logging
import os
import threading
import time

from schemas.stack import StackError, ZenohConfig, load_stack
from services.runtime.bus import Bus
from services.runtime.health import HealthState
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.node_cli import install_signal_handlers, session_or_exit
from services.runtime.stats import Stats

log = logging.getLogger(__name__)

#: the router's name as a service (liveliness token, health, TLS identity)
ROUTER = "router"


def router_config(args: argparse.Namespace) -> tuple[ZenohConfig, str]:
    """The router's session settings and vehicle: the command line, else the stack's
    [zenoh] (its listen/connect only when the stack's own mode is router: the services'
    connect endpoint is the router itself), its TLS directory and vehicle."""
    stack = load_stack(args.stack) if args.stack else None
    base = stack.zenoh if stack else ZenohConfig()
    own = base.mode == "router"
    cfg = ZenohConfig(mode="router",
                      listen=args.listen or (base.listen if own else []) or ["tcp/127.0.0.1:7447"],
                      connect=args.connect or (base.connect if own else []),
                      multicast_scouting=args.multicast_scouting, shm=base.shm,
                      config_file=args.config_file or base.config_file, tls_dir=base.tls_dir)
    return cfg, args.vehicle or (stack.vehicle if stack else "v1")


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight router", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="endpoint to listen on, repeatable (default tcp/127.0.0.1:7447)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="other routers to connect to (repeatable)")
    p.add_argument("--config-file", metavar="FILE",
                   help="Zenoh JSON5 config applied first (e.g. deploy/zenoh/router-tls.json5: access control)")
    p.add_argument("--stack", metavar="FILE", help="vehicle, TLS directory (and a router-mode [zenoh]) of this stack")
    p.add_argument("--vehicle", help="vehicle whose liveliness tokens are logged (default: the stack's, else v1)")
    p.add_argument("--multicast-scouting", action="store_true", help="enable multicast scouting")
    args = p.parse_args(argv)
    try:
        cfg, vehicle = router_config(args)
    except StackError as e:
        log.error("%s", e)
        return 2
    stop = threading.Event()
    install_signal_handlers(stop.set)
    with session_or_exit(cfg, ROUTER) as session:
        watcher = LivelinessWatcher(session, vehicle)
        bus = Bus(session, vehicle, shm=False)
        token = bus.declare_alive(ROUTER)
        health = HealthState(ROUTER, Stats())
        health.state = "running"
        health_pub = bus.publisher("health/{service}", ROUTER)
        where = f"ZENOH_CONFIG={os.environ['ZENOH_CONFIG']}" if os.environ.get("ZENOH_CONFIG") \
            else " ".join(cfg.listen)
        log.info("router %s listening on %s", session.zid(), where)
        print(f"router ready: {where}", flush=True)
        while not stop.wait(1.0):
            health.beat()
            health_pub.put(health.message(time.monotonic_ns()))
        token.undeclare()
        watcher.close()
        bus.close()
    log.info("router stopped")
    return 0
