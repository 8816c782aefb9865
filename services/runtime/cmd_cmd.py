"""`contractflight cmd SERVICE VERB [ARGUMENT]`: send a Command to a running service and
print its CommandReply (e.g. ``cmd bridge arm``, ``cmd bridge offboard``, ``cmd bridge
land``, ``cmd mpc ping``, ``cmd fusion shutdown``). Exit 0 when the service answers ok,
1 when it refuses, 3 when no answer came within --timeout."""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time

from schemas.messages import Command, CommandReply
from services.runtime.bus import Bus
from services.runtime.node_cli import add_common_arguments, session_or_exit, stack_or_exit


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
    with session_or_exit(stack.zenoh) as session:
        bus = Bus(session, stack.vehicle)
        time.sleep(0.3)  # let the reply subscription propagate
        reply = send_command(bus, args.service, args.verb, args.argument, args.value, args.timeout)
        bus.close()
    if reply is None:
        print(f"{args.service} {args.verb}: no reply within {args.timeout} s", file=sys.stderr)
        return 3
    print(f"{args.service} {args.verb}: {'ok' if reply.ok else 'REFUSED'}: {reply.message}")
    return 0 if reply.ok else 1
