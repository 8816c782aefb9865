"""The command line of a node process: common options, the stack file with overrides,
the node's config file, and ``run_node`` (parse, build, run until SIGINT/SIGTERM)."""
from __future__ import annotations

import argparse
import logging
import signal
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec

from schemas.stack import StackConfig, StackError, ZenohConfig, load_stack, load_toml_struct
from services.runtime.session import DEFAULT_IDENTITY, SessionConfigError, open_session

if TYPE_CHECKING:
    from services.runtime.node import Node

#: where services look for the stack's router when no endpoint is configured
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """Options every node (and bus tool) accepts."""
    g = parser.add_argument_group("bus")
    g.add_argument("--stack", metavar="FILE", help="stack file (TOML): vehicle, zenoh, services")
    g.add_argument("--vehicle", help="vehicle name in cf/<vehicle>/... (default: stack's, else v1)")
    g.add_argument("--mode", choices=["peer", "client", "router"], help="zenoh session mode")
    g.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help=f"zenoh endpoint to connect to, repeatable (default {DEFAULT_ROUTER} "
                        "when neither --connect nor --listen nor a stack file is given)")
    g.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7448 (repeatable)")
    g.add_argument("--clock", choices=["wall", "topic"],
                   help="stack clock: wall (real time) or topic (stepped by cf/<vehicle>/clock)")


def stack_from_args(args: argparse.Namespace) -> StackConfig:
    """The stack file (or defaults) with command-line overrides applied."""
    stack = load_stack(args.stack) if args.stack else StackConfig()
    z = stack.zenoh
    connect = list(args.connect or z.connect)
    listen = list(args.listen or z.listen)
    if not args.stack and not connect and not listen and (args.mode or "peer") != "router":
        connect = [DEFAULT_ROUTER]
    zenoh_cfg = msgspec.structs.replace(z, mode=args.mode or z.mode, connect=connect, listen=listen)
    return msgspec.structs.replace(stack, vehicle=args.vehicle or stack.vehicle,
                                   clock=args.clock or stack.clock, zenoh=zenoh_cfg)


def stack_or_exit(args: argparse.Namespace) -> StackConfig:
    """``stack_from_args`` for command-line tools: a bad stack file logs and exits 2."""
    try:
        return stack_from_args(args)
    except StackError as e:
        logging.getLogger("cf.cli").error("%s", e)
        raise SystemExit(2) from None


def session_or_exit(cfg: ZenohConfig, identity: str = DEFAULT_IDENTITY):
    """``open_session`` (as ``identity``: its TLS certificate) for command-line tools: a bad
    zenoh config logs and exits 2."""
    try:
        return open_session(cfg, identity)
    except SessionConfigError as e:
        logging.getLogger("cf.cli").error("%s", e)
        raise SystemExit(2) from None


def build_parser(node_cls: type[Node], prog: str | None = None) -> argparse.ArgumentParser:
    doc = (node_cls.__doc__ or "").strip()
    parser = argparse.ArgumentParser(prog=prog or f"contractflight {node_cls.service}",
                                     description=doc.splitlines()[0] if doc else None,
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--config", metavar="FILE",
                        help=f"{node_cls.config_type.__name__} TOML file (default: the stack's "
                             "entry for this service, else built-in defaults)")
    add_common_arguments(parser)
    node_cls.add_arguments(parser)
    return parser


def load_node_config(node_cls: type[Node], args: argparse.Namespace, stack: StackConfig) -> Any:
    path = args.config
    if not path and args.stack:
        try:
            spec = stack.service(node_cls.service)
            if spec.config:
                path = str(Path(args.stack).parent / spec.config)
        except KeyError:
            pass
    return load_toml_struct(path, node_cls.config_type) if path else node_cls.config_type()


def run_node(node_cls: type[Node], argv: list[str], prog: str | None = None) -> int:
    """Parse options, build the node, run it until SIGINT/SIGTERM. Returns the exit code."""
    args = build_parser(node_cls, prog).parse_args(argv)
    log = logging.getLogger(f"cf.{node_cls.service}")
    try:
        stack = stack_from_args(args)
        config = load_node_config(node_cls, args, stack)
    except StackError as e:
        log.error("%s", e)
        return 2
    if stack.clock == "lockstep":
        log.error("%s: clock = \"lockstep\" runs every node in one process (LockstepStack, "
                  "services/runtime/lockstep.py), not as separate processes", args.stack)
        return 2
    node = node_cls(stack, config, args)
    install_signal_handlers(node.stop)
    node.log.info("starting %s on vehicle %s (%s, connect=%s, listen=%s)", node.service,
                  stack.vehicle, stack.zenoh.mode, stack.zenoh.connect, stack.zenoh.listen)
    try:
        rc = node.run()
    except SessionConfigError as e:
        log.error("%s", e)
        return 2
    node.log.info("%s stopped (exit code %d)", node.service, rc)
    return rc


def install_signal_handlers(stop: Callable[[], None]) -> None:
    def handler(signum, _frame):
        stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
