"""The Node base: every service process is one Node (DESIGN.md §3, the adapter layer).

A node declares its inputs, outputs and periodic work in ``setup``; the runtime opens
the Zenoh session, declares the liveliness token, publishes Health at 1 Hz, answers
commands on ``cf/<vehicle>/cmd/<service>``, and runs every callback and timer on ONE
worker thread, so the core it wraps needs no locks. SIGINT/SIGTERM stop it cleanly
within a second (every wait in the runtime is at most 0.1 s).

Example (see docs/ARCHITECTURE.md)::

    class FusionNode(Node):
        service = "fusion"
        config_type = FusionConfig

        def setup(self):
            self.core = FusionCore(self.config)
            self.pub = self.publisher(StateEstimate)
            self.subscribe(ImuSample, self.on_imu)
            self.every(0.05, self.tick)

    def main(argv): return run_node(FusionNode, argv)
"""
from __future__ import annotations

import argparse
import logging
import signal
import threading
import time
from pathlib import Path
from typing import Any, Callable

import msgspec

from schemas.messages import ClockTick, Command, CommandReply, Message
from schemas.stack import StackConfig, StackError, ZenohConfig, load_stack, load_toml_struct
from schemas.topics import Topic, topic_for
from services.runtime.bus import Bus, Publisher
from services.runtime.clock import Clock, SteppedClock, WallClock
from services.runtime.health import HealthState
from services.runtime.inbox import Inbox
from services.runtime.liveliness import declare_alive
from services.runtime.ratelog import RateLimitedLog
from services.runtime.session import SessionConfigError, open_session
from services.runtime.stats import Stats

#: where services look for the stack's router when no endpoint is configured
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
#: default bound of a subscription queue [messages]
DEFAULT_QUEUE = 64
#: command request ids remembered to answer retries without acting twice
COMMANDS_REMEMBERED = 256
#: time spent serving already-queued messages after a stop request [s]
DRAIN_ON_STOP_S = 0.3
#: ``on_command`` returns this to answer later with ``Node.reply`` (e.g. after a device's ack)
DEFERRED = ("deferred", "")


class NoConfig(msgspec.Struct):
    """Config of a node that has none."""


class _Timer:
    __slots__ = ("period_ns", "next_ns", "fn", "overruns")

    def __init__(self, period_ns: int, next_ns: int, fn: Callable[[int], None]) -> None:
        self.period_ns, self.next_ns, self.fn, self.overruns = period_ns, next_ns, fn, 0


class Node:
    """Base class of a service process. Subclasses set ``service`` and ``config_type``
    and override ``setup`` (and optionally ``teardown``, ``on_command``)."""

    service: str = "node"
    config_type: type = NoConfig

    def __init__(self, stack: StackConfig, config: Any, args: argparse.Namespace | None = None,
                 clock: Clock | None = None) -> None:
        self.stack = stack
        self.vehicle = stack.vehicle
        self.config = config
        self.args = args or argparse.Namespace()
        self.log = logging.getLogger(f"cf.{self.service}")
        self.ratelog = RateLimitedLog(self.log)
        self.stats = Stats()
        self.health = HealthState(self.service, self.stats)
        self.clock: Clock = clock or (SteppedClock() if stack.clock == "topic" else WallClock())
        self.stop_event = threading.Event()
        self._inbox = Inbox()
        self._timers: list[_Timer] = []
        self.bus: Bus | None = None
        self.callback_errors = 0
        self._answered: dict[int, CommandReply | None] = {}  # request_id -> reply (None: pending)

    # ---- what subclasses call from setup() -------------------------------------------
    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        """Extra command-line options of this service (values land in ``self.args``)."""

    def setup(self) -> None:
        """Declare publishers, subscriptions and timers."""

    def teardown(self) -> None:
        """Release what setup acquired (called on the worker thread)."""

    def on_command(self, cmd: Command) -> tuple[bool, str] | None:
        """Handle a service-specific command verb; None means unknown verb."""
        return None

    def publisher(self, what: type | str | Topic, service: str = "") -> Publisher:
        return self.bus.publisher(what, service)

    def subscribe(self, what: type | str | Topic, callback: Callable[[Any], None], *,
                  latest: bool = False, maxlen: int = DEFAULT_QUEUE, service: str = "",
                  key: str | None = None) -> None:
        """Deliver decoded messages to ``callback`` on the worker thread.

        latest=True keeps only the newest pending message (newest wins); otherwise a
        FIFO of ``maxlen`` whose oldest entry is dropped (and counted) when full.
        """
        topic = topic_for(what)
        holder: dict[str, Any] = {}
        slot = self._inbox.slot(callback, 1 if latest else maxlen,
                                lambda: _count_drop(holder["sub"]))
        holder["sub"] = self.bus.subscribe(topic, lambda m: self._inbox.push(slot, m), service, key)

    def every(self, period_s: float, fn: Callable[[int], None]) -> None:
        """Call ``fn(now_ns)`` every ``period_s`` seconds of stack time (no catch-up bursts)."""
        period_ns = int(round(period_s * 1e9))
        if period_ns <= 0:
            raise ValueError(f"timer period must be > 0 s, got {period_s}")
        self._timers.append(_Timer(period_ns, self.clock.now_ns() + period_ns, fn))

    def at(self, t_ns: int, fn: Callable[[int], None]) -> None:
        """Call ``fn(now_ns)`` once, on the worker thread, as soon as the stack clock reaches
        ``t_ns`` (the worker sleeps until exactly then: for logical-execution-time work).
        Call it from the worker thread (setup, callbacks, timers)."""
        self._timers.append(_Timer(0, int(t_ns), fn))

    def reply(self, cmd: Command, ok: bool, text: str) -> None:
        """Answer ``cmd`` on ``cmd/<service>/reply``; for verbs whose ``on_command``
        returned ``DEFERRED`` (the runtime answers every other command itself)."""
        reply = CommandReply(stamp_ns=self.clock.now_ns(), request_id=cmd.request_id, ok=ok, message=text)
        self._answered[cmd.request_id] = reply
        self._reply_pub.put(reply)

    def stop(self) -> None:
        self.stop_event.set()
        self._inbox.wake()

    # ---- the runtime ----------------------------------------------------------------
    def run(self) -> int:
        """Open the session, set up, serve until stopped, tear down, close."""
        zcfg = self.stack.zenoh
        with open_session(zcfg) as session:
            self.bus = Bus(session, self.vehicle, self.stats, shm=zcfg.shm)
            token = None
            try:
                self._declare_runtime_topics()
                self.setup()
                # alive only once every input is subscribed: whoever waits for the token
                # may publish to us at once
                token = declare_alive(session, self.vehicle, self.service)
                self.health.state = "running"
                reporter = threading.Thread(target=self._health_loop, name=f"{self.service}-health",
                                            daemon=True)
                reporter.start()
                self._serve()
                self._drain(DRAIN_ON_STOP_S)
            finally:
                self.health.state = "stopping"
                try:
                    self.teardown()
                finally:
                    if token is not None:
                        token.undeclare()
                    self.bus.close()
        return 0

    def _declare_runtime_topics(self) -> None:
        if isinstance(self.clock, SteppedClock):
            clock = self.clock
            self.bus.subscribe(ClockTick, lambda t: (clock.advance_to(t.stamp_ns), self._inbox.wake()))
        self._health_pub = self.bus.publisher("health/{service}", self.service)
        self._reply_pub = self.bus.publisher("cmd/{service}/reply", self.service)
        self.subscribe("cmd/{service}", self._on_command_msg, service=self.service)

    def _serve(self) -> None:
        stepped = isinstance(self.clock, SteppedClock)
        while not self.stop_event.is_set():
            now = self.clock.now_ns()
            next_due = self._run_due_timers(now)
            wait_s = 0.1 if (stepped or next_due is None) else (next_due - self.clock.now_ns()) / 1e9
            item = self._inbox.pop(max(0.0, min(wait_s, 0.1)))
            self.health.worker_beat = time.monotonic()
            if item is not None:
                slot, msg = item
                self._guarded(slot.callback, msg)

    def _drain(self, budget_s: float) -> None:
        """Serve what is already queued at stop (a recorder keeps its tail), for at most budget_s."""
        deadline = time.monotonic() + budget_s
        while time.monotonic() < deadline:
            item = self._inbox.pop(0.0)
            if item is None:
                return
            slot, msg = item
            self._guarded(slot.callback, msg)

    def _run_due_timers(self, now: int) -> int | None:
        next_due = None
        for t in list(self._timers):
            if t.next_ns <= now and t.period_ns == 0:  # one-shot (Node.at)
                self._timers.remove(t)
                self._guarded(t.fn, now)
                continue
            if t.next_ns <= now:
                self._guarded(t.fn, now)
                t.next_ns += t.period_ns
                if t.next_ns <= now:  # behind: skip missed periods rather than burst
                    t.overruns += 1
                    t.next_ns = now + t.period_ns
            next_due = t.next_ns if next_due is None else min(next_due, t.next_ns)
        return next_due

    def _guarded(self, fn: Callable, arg: Any) -> None:
        try:
            fn(arg)
        except Exception as e:
            self.callback_errors += 1
            self.health.error(f"{getattr(fn, '__name__', fn)}: {e!r}")
            self.ratelog.error(f"cb/{getattr(fn, '__name__', '')}", "callback %s failed: %r",
                               getattr(fn, "__name__", fn), e)

    def _health_loop(self) -> None:
        period = self.stack.health_period_s
        while not self.stop_event.wait(period):
            try:
                self._health_pub.put(self.health.message(self.clock.now_ns()))
            except Exception as e:
                self.ratelog.warning("health", "health publish failed: %r", e)

    def _on_command_msg(self, cmd: Command) -> None:
        if cmd.target not in (self.service, "*"):
            return
        if cmd.request_id in self._answered:  # a sender's retry: act once, answer again
            reply = self._answered[cmd.request_id]
            if reply is not None:
                self._reply_pub.put(reply)
            return
        self._answered[cmd.request_id] = None
        while len(self._answered) > COMMANDS_REMEMBERED:
            self._answered.pop(next(iter(self._answered)))
        if cmd.verb == "ping":
            ok, text = True, "pong"
        elif cmd.verb == "shutdown":
            ok, text = True, "shutting down"
        else:
            result = self.on_command(cmd)
            if result is DEFERRED:
                return
            ok, text = result if result is not None else (False, f"unknown verb {cmd.verb!r}")
        self.reply(cmd, ok, text)
        if cmd.verb == "shutdown":
            self.stop()


def _count_drop(sub) -> None:
    sub.counter.drops += 1


# ---- command line -----------------------------------------------------------------------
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


def session_or_exit(cfg: ZenohConfig):
    """``open_session`` for command-line tools: a bad zenoh config logs and exits 2."""
    try:
        return open_session(cfg)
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


def load_node_config(node_cls: type[Node], args: argparse.Namespace, stack: StackConfig):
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
    try:
        stack = stack_from_args(args)
        config = load_node_config(node_cls, args, stack)
    except StackError as e:
        logging.getLogger(f"cf.{node_cls.service}").error("%s", e)
        return 2
    node = node_cls(stack, config, args)
    install_signal_handlers(node.stop)
    node.log.info("starting %s on vehicle %s (%s, connect=%s, listen=%s)", node.service,
                  stack.vehicle, stack.zenoh.mode, stack.zenoh.connect, stack.zenoh.listen)
    rc = node.run()
    node.log.info("%s stopped", node.service)
    return rc


def install_signal_handlers(stop: Callable[[], None]) -> None:
    def handler(signum, _frame):
        stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
