"""A whole stack in one process, in lockstep (DESIGN.md §2, §7): the stack file's real
nodes on one LocalNetwork, served by one LockstepExecutor on a SteppedClock.

    stack = LockstepStack.from_file("deploy/stacks/lockstep-injected.toml",
                                    configs={"mpc": mpc_cfg}, args={"sim": ["--seed", "3"]})
    stack.start()                          # setup() of every node in file order
    stack.tap(AttitudeSetpoint, cb)        # cb(msg) synchronously, for any topic
    stack.run_for(10.0)                    # 10 s of stack time
    reply = stack.command("bridge", "arm") # runs the stack until the reply (or timeout_s)
    stack.close()                          # teardown in reverse order

Services are built from the ``[[services]]`` entries exactly as the launcher builds the
processes (services/runtime/service_spec.py); entries whose command runs no Node (the
router) and disabled ones are skipped. Nothing here reads the wall clock: the same stack
run twice publishes the same messages in the same order.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec

from schemas.messages import Command, CommandReply
from schemas.stack import RECORDER, StackConfig, StackError, load_stack
from schemas.topics import Topic
from services.runtime import mavlink_pipe
from services.runtime.clock import SteppedClock
from services.runtime.executor import LockstepExecutor
from services.runtime.local_bus import LocalBus, LocalNetwork, Subscription
from services.runtime.node import Node
from services.runtime.registry import is_node_command
from services.runtime.service_spec import check_entries, resolve_service

log = logging.getLogger(__name__)


class LockstepStack:
    """The nodes of one stack on one executor (see the module doc)."""

    def __init__(self, stack: StackConfig, stack_path: str | Path | None = None,
                 configs: dict[str, Any] | None = None, args: dict[str, list[str]] | None = None,
                 check_encoding: bool = False, metered: bool = False) -> None:
        self.stack = msgspec.structs.replace(stack, clock="lockstep")
        self.path = Path(stack_path) if stack_path else None
        self.clock = SteppedClock()
        self.executor = LockstepExecutor(self.clock, metered)
        self.network = LocalNetwork(check_encoding)
        self.bus = LocalBus(self.network, self.stack.vehicle)   # the stack's own: taps, commands
        self.nodes: dict[str, Node] = {}
        configs, args = configs or {}, args or {}
        check_entries(self.stack, self.path, cpus=False)
        names = {spec.name for spec in self.stack.services}
        unknown = sorted((set(configs) | set(args)) - names)
        if unknown:
            raise StackError(f"{self.path or 'stack'}: overrides for {unknown}: no such service; "
                             f"services: {sorted(names)}")
        for spec in self.stack.services:
            if not spec.enabled or not is_node_command(spec.command):
                continue
            r = resolve_service(spec, self.path, args.get(spec.name), configs.get(spec.name))
            self.nodes[spec.name] = r.node_cls(self.stack, r.config, r.args, clock=self.clock)
        if self.stack.record:   # the recorder first: it sees what the others publish in setup
            r = resolve_service(RECORDER, self.path)
            self.nodes = {RECORDER.name: r.node_cls(self.stack, r.config, r.args, clock=self.clock), **self.nodes}
        self._started: list[Node] = []
        self._cmd_pubs: dict[str, Any] = {}
        self._request_id = 0

    @classmethod
    def from_file(cls, path: str | Path, configs: dict[str, Any] | None = None,
                  args: dict[str, list[str]] | None = None, check_encoding: bool = False,
                  metered: bool = False) -> LockstepStack:
        """The stack of a stack file; ``check_encoding`` encodes every message (tests);
        ``metered`` times every node's callbacks (``cost_s``)."""
        return cls(load_stack(path), path, configs, args, check_encoding, metered)

    # ---- lifecycle ----------------------------------------------------------------------
    def add(self, name: str, node: Node) -> None:
        """One more node (e.g. a test's or a recorder's), built on ``self.clock``; before start."""
        if self._started:
            raise RuntimeError("LockstepStack.add after start")
        if name in self.nodes:
            raise ValueError(f"the stack already has a node {name!r}")
        if node.clock is not self.clock:
            raise ValueError(f"node {name!r} must be built with clock=stack.clock")
        self.nodes[name] = node

    def start(self) -> None:
        """``setup()`` of every node in file order (a failure closes those already started)."""
        for name, node in self.nodes.items():
            try:
                node.start_lockstep(self.network, self.executor)
            except Exception:
                log.error("lockstep: %s failed to start; stopping the others", name)
                self._started.append(node)  # its teardown runs too, as in a process
                self.close()
                raise
            self._started.append(node)

    def close(self) -> None:
        """Tear every started node down, in reverse order; forget the MAVLink pipes."""
        while self._started:
            node = self._started.pop()
            try:
                node.close_lockstep()
            except Exception as e:
                log.error("lockstep: teardown of %s failed: %r", node.service, e)
        mavlink_pipe.reset()
        self.bus.close()

    def __enter__(self) -> LockstepStack:
        if not self._started:
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- observing and driving ----------------------------------------------------------
    def tap(self, what: type | str | Topic, callback: Callable[[Any], object], service: str = "",
            key: str | None = None) -> Subscription:
        """``callback(msg)`` synchronously for every message of a topic (read-only use)."""
        return self.bus.subscribe(what, callback, service, key)

    def tap_all(self, callback: Callable[[str, Any], None]) -> int:
        """``callback(key, msg)`` for every message on this vehicle's keys."""
        return self.bus.tap_all(callback)

    def now_ns(self) -> int:
        return self.clock.now_ns()

    def run_until(self, t_ns: int, stop: Callable[[], bool] | None = None) -> bool:
        return self.executor.run_until(t_ns, stop)

    def run_for(self, seconds: float, stop: Callable[[], bool] | None = None) -> bool:
        return self.executor.run_for(seconds, stop)

    def command(self, service: str, verb: str, argument: str = "", value: float = 0.0,
                timeout_s: float = 5.0) -> CommandReply | None:
        """Send a Command to ``service`` and run the stack until its reply arrives, or
        ``timeout_s`` of stack time passes (then None)."""
        self._request_id += 1
        rid = self._request_id
        got: list[CommandReply] = []
        sub = self.tap("cmd/{service}/reply", lambda r: got.append(r) if r.request_id == rid else None,
                       service=service)
        pub = self._cmd_pubs.get(service) or self._cmd_pubs.setdefault(
            service, self.bus.publisher("cmd/{service}", service))
        try:
            pub.put(Command(stamp_ns=self.now_ns(), target=service, verb=verb, request_id=rid,
                            argument=argument, value=value))
            self.executor.run_until(self.now_ns() + int(round(timeout_s * 1e9)), lambda: bool(got))
        finally:
            sub.undeclare()
        return got[0] if got else None

    def cost_s(self, by_callback: bool = False) -> dict[str, float]:
        """Wall time spent in each node's callbacks so far [s] (a ``metered`` stack; else 0),
        per node or per ``node.callback``: where a lockstep run's time goes. A diagnostic,
        never read by a node."""
        if not by_callback:
            return {name: getattr(node._driver, "cost_s", 0.0) for name, node in self.nodes.items()}
        return {f"{name}.{cb}": t for name, node in self.nodes.items()
                for cb, t in getattr(node._driver, "costs", {}).items()}

    def callback_errors(self) -> dict[str, int]:
        """Failed callbacks per node (logged and counted by each node, as in a process)."""
        return {name: node.callback_errors for name, node in self.nodes.items()}
