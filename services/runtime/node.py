"""The Node base: every service is one Node (DESIGN.md §3, the adapter layer).

A node declares its inputs, outputs and periodic work in ``setup``; the runtime gives it
a bus, declares its liveliness token, publishes Health, answers commands on
``cf/<vehicle>/cmd/<service>`` and serves every callback and timer in one order, so the
core it wraps needs no locks. The same class runs on either transport:

- a process (``run``): a Zenoh session, one worker thread (services/runtime/thread_driver.py);
  SIGINT/SIGTERM stop it within a second (every wait is at most 0.1 s);
- lockstep (``start_lockstep``): a LocalBus in one process with the other nodes, served by
  the stack's LockstepExecutor on the SteppedClock (services/runtime/lockstep.py).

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
import threading
from collections.abc import Callable
from typing import Any

import msgspec

from schemas.messages import Command
from schemas.stack import StackConfig
from schemas.topics import Topic, topic_for
from services.runtime import node_lifecycle
from services.runtime.clock import Clock, SteppedClock, WallClock
from services.runtime.command_server import COMMANDS_REMEMBERED, DEFERRED, CommandServer
from services.runtime.health import HealthState
from services.runtime.node_cli import (  # noqa: F401
    DEFAULT_ROUTER,
    add_common_arguments,
    build_parser,
    install_signal_handlers,
    load_node_config,
    run_node,
    session_or_exit,
    stack_from_args,
    stack_or_exit,
)
from services.runtime.ratelog import RateLimitedLog
from services.runtime.stats import Stats

__all__ = ["Node", "NoConfig", "DEFERRED", "COMMANDS_REMEMBERED", "run_node", "build_parser"]

#: default bound of a subscription queue [messages]
DEFAULT_QUEUE = 64


class NoConfig(msgspec.Struct):
    """Config of a node that has none."""


class Node:
    """Base class of a service. Subclasses set ``service`` and ``config_type`` and override
    ``setup`` (and optionally ``teardown``, ``on_command``, ``add_arguments``)."""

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
        self.clock: Clock = clock or (SteppedClock() if stack.clock != "wall" else WallClock())
        self.stop_event = threading.Event()
        self.lockstep = False
        self.bus: Any = None
        self.callback_errors = 0
        self._driver: Any = None
        self._token: Any = None
        self._watchers: list[Any] = []
        self._health_pub: Any = None
        self._reply_pub: Any = None
        self._commands = CommandServer(self.service, self.on_command, lambda r: self._reply_pub.put(r),
                                       lambda: self.clock.now_ns(), self.stop)

    # ---- what subclasses override ---------------------------------------------------------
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

    # ---- what subclasses call -------------------------------------------------------------
    def publisher(self, what: type | str | Topic, service: str = "") -> Any:
        return self.bus.publisher(what, service)

    def subscribe(self, what: type | str | Topic, callback: Callable[[Any], object], *,
                  latest: bool = False, maxlen: int = DEFAULT_QUEUE, service: str = "",
                  key: str | None = None) -> Any:
        """Deliver messages to ``callback`` in the node's order (the worker, or the executor).

        latest=True keeps only the newest pending message (newest wins); otherwise a
        FIFO of ``maxlen`` whose oldest entry is dropped (and counted) when full.
        """
        subs: list[Any] = []
        push = self._driver.queue(callback, 1 if latest else maxlen, lambda: _count_drop(subs[0]))
        subs.append(self.bus.subscribe(topic_for(what), push, service, key))
        return subs[0]

    def every(self, period_s: float, fn: Callable[[int], object]) -> None:
        """Call ``fn(now_ns)`` every ``period_s`` seconds of stack time (no catch-up bursts)."""
        period_ns = int(round(period_s * 1e9))
        if period_ns <= 0:
            raise ValueError(f"timer period must be > 0 s, got {period_s}")
        self._driver.every(period_ns, fn)

    def at(self, t_ns: int, fn: Callable[[int], object]) -> None:
        """Call ``fn(now_ns)`` once, in the node's order, when the stack clock reaches ``t_ns``
        (the worker sleeps until exactly then: for logical-execution-time work). Call it from
        the node's own callbacks, timers or setup."""
        self._driver.at(int(t_ns), fn)

    def input_queue(self, callback: Callable[[Any], object], maxlen: int = DEFAULT_QUEUE,
                    on_drop: Callable[[], None] | None = None) -> Callable[[Any], object]:
        """A thread-safe, never-blocking push for inputs that are not bus messages (e.g. a
        receive thread); items reach ``callback`` in the node's order. A full queue drops its
        oldest item and calls ``on_drop``."""
        return self._driver.queue(callback, maxlen, on_drop)

    def watch_liveliness(self, callback: Callable[[str, bool], None]) -> Any:
        """``callback(service, alive)`` in the node's order for every token of this vehicle
        (those alive now first). Returns the watcher (``.alive()``, ``.close()``)."""
        def on_change(item: tuple[str, bool]) -> None:
            callback(*item)

        on_change.__name__ = getattr(callback, "__name__", "on_liveliness")
        push = self.input_queue(on_change)
        watcher = self.bus.watch_liveliness(lambda service, alive: push((service, alive)))
        self._watchers.append(watcher)
        return watcher

    def reply(self, cmd: Command, ok: bool, text: str) -> None:
        """Answer ``cmd`` on ``cmd/<service>/reply``; for verbs whose ``on_command``
        returned ``DEFERRED`` (the runtime answers every other command itself)."""
        self._commands.reply(cmd, ok, text)

    def stop(self) -> None:
        """End the node: a process leaves its worker loop; in lockstep the node is served no
        more and its token goes at once (as a process's does when it exits)."""
        self.stop_event.set()
        if self._driver is not None:
            self._driver.wake()
            if self.lockstep:
                self._driver.close()
                self._undeclare_token()

    # ---- how it runs (services/runtime/node_lifecycle.py) ----------------------------------
    def run(self) -> int:
        """As a process: open the session, set up, serve until stopped, tear down, close."""
        return node_lifecycle.run_process(self)

    def start_lockstep(self, network: Any, executor: Any) -> None:
        """In lockstep: a LocalBus on ``network``, served by ``executor`` (LockstepStack calls it)."""
        node_lifecycle.start_lockstep(self, network, executor)

    def close_lockstep(self) -> None:
        """In lockstep: stop serving this node, tear it down, release its bus entities."""
        self.stop()
        node_lifecycle.finish(self)

    def _publish_health(self) -> None:
        try:
            self._health_pub.put(self.health.message(self.clock.now_ns()))
        except Exception as e:
            self.ratelog.warning("health", "health publish failed: %r", e)

    def _callback_failed(self, fn: Callable, e: BaseException) -> None:
        name = getattr(fn, "__name__", repr(fn))
        self.callback_errors += 1
        self.health.error(f"{name}: {e!r}")
        self.ratelog.error(f"cb/{name}", "callback %s failed: %r", name, e)

    def _undeclare_token(self) -> None:
        token, self._token = self._token, None
        if token is not None:
            token.undeclare()


def _count_drop(sub: Any) -> None:
    sub.counter.drops += 1
