"""`contractflight cmd SERVICE VERB [ARGUMENT]`: send a Command to a running service and
print its CommandReply (e.g. ``cmd bridge arm``, ``cmd bridge offboard``, ``cmd bridge
land``, ``cmd mpc ping``, ``cmd fusion shutdown``). The command is resent every second
until its reply comes, and the bus is reconnected to while the router restarts, all within
--timeout. Sent as the ``operator`` TLS identity. Exit 0 when the service answers ok, 1 when
it refuses, 2 on a bad stack or zenoh configuration, 3 when no answer came within --timeout."""
from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
import time

import zenoh

from schemas.messages import Command, CommandReply
from services.runtime.bus import Bus
from services.runtime.node_cli import add_common_arguments, stack_or_exit
from services.runtime.session import SessionConfigError, build_config, effective_mode

log = logging.getLogger(__name__)

#: the TLS identity of operator commands (only it may send cmd/* on a companion stack)
OPERATOR = "operator"
#: pause between attempts to reach an unreachable bus [s]
OPEN_RETRY_S = 0.5


def send_command(bus: Bus, service: str, verb: str, argument: str = "", value: float = 0.0,
                 timeout_s: float = 10.0) -> CommandReply | None:
    """Publish one Command and wait for its reply (matched by request_id)."""
    request_id = (os.getpid() << 16 | int(time.monotonic_ns() & 0xFFFF)) & 0x7FFFFFFF
    got: list[CommandReply] = []
    done = threading.Event()

    def on_reply(r: CommandReply) -> None:
        if r.request_id == request_id:
            got.append(r)
            done.set()

    sub = bus.subscribe("cmd/{service}/reply", on_reply, service=service)
    pub = bus.publisher("cmd/{service}", service)
    deadline = time.monotonic() + timeout_s
    try:
        while not done.is_set() and time.monotonic() < deadline:  # resend until matched
            pub.put(Command(stamp_ns=time.monotonic_ns(), target=service, verb=verb,
                            request_id=request_id, argument=argument, value=value))
            done.wait(min(1.0, max(0.0, deadline - time.monotonic())))
    finally:
        sub.undeclare()
        pub.undeclare()
    return got[0] if got else None


def open_with_retry(stack_zenoh, deadline: float) -> zenoh.Session | None:
    """A session as the operator, retried until ``deadline`` while the router cannot be
    reached (a client's open fails then; the launcher is restarting it). A configuration
    fault is not retried (SessionConfigError)."""
    conf = build_config(stack_zenoh, OPERATOR)
    client = effective_mode(stack_zenoh) == "client"
    while True:
        if client:   # a client's open waits for the router: at most until our deadline
            remaining_ms = max(0, int((deadline - time.monotonic()) * 1000))
            conf.insert_json5("connect/timeout_ms", str(remaining_ms))
        try:
            return zenoh.open(conf)
        except Exception as e:
            if time.monotonic() + OPEN_RETRY_S > deadline:
                log.error("cannot reach the bus (%s, connect=%s): %s", stack_zenoh.mode,
                          stack_zenoh.connect, e)
                return None
            log.warning("bus not reachable yet, retrying in %.1f s: %s", OPEN_RETRY_S, e)
            time.sleep(OPEN_RETRY_S)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight cmd", description=__doc__.splitlines()[0])
    p.add_argument("service", help="target service (bridge, mpc, fusion, vo, sim, ...)")
    p.add_argument("verb", help="command verb (ping, shutdown, or the service's own verbs)")
    p.add_argument("argument", nargs="?", default="", help="verb-specific argument")
    p.add_argument("--value", type=float, default=0.0, help="verb-specific number")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the reply [s]")
    add_common_arguments(p)
    args = p.parse_args(argv)
    stack = stack_or_exit(args)
    deadline = time.monotonic() + args.timeout
    try:
        session = open_with_retry(stack.zenoh, deadline)
    except SessionConfigError as e:
        log.error("%s", e)
        return 2
    reply = None
    if session is not None:
        with session:
            bus = Bus(session, stack.vehicle, shm=False)
            time.sleep(0.3)  # let the reply subscription propagate
            reply = send_command(bus, args.service, args.verb, args.argument, args.value,
                                 max(0.0, deadline - time.monotonic()))
            bus.close()
    if reply is None:
        print(f"{args.service} {args.verb}: no reply within {args.timeout} s", file=sys.stderr)
        return 3
    print(f"{args.service} {args.verb}: {'ok' if reply.ok else 'REFUSED'}: {reply.message}")
    return 0 if reply.ok else 1
