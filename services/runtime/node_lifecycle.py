"""How a Node runs (the lifecycle half of services/runtime/node.py): as a process on a
Zenoh session with the thread driver, or in lockstep on a LocalBus with the executor's
driver. Both set up the runtime's own topics (health, commands, the stepped clock's
ticks in a process), call ``setup``, declare the liveliness token, publish Health, and at
the end tear down and release everything in reverse."""
from __future__ import annotations

import gc
import logging
import weakref
from typing import TYPE_CHECKING, Any

from schemas.messages import ClockTick
from services.runtime.clock import SteppedClock
from services.runtime.health import HealthState
from services.runtime.lockstep_driver import LockstepDriver
from services.runtime.stats import Stats
from services.runtime.thread_driver import ThreadDriver

if TYPE_CHECKING:
    from services.runtime.node import Node

#: time spent serving already-queued messages after a stop request [s]
DRAIN_ON_STOP_S = 0.3
#: exit codes of a node process whose setup() failed: on its input (a ValueError: a config
#: value, a key file; restarting cannot help) or otherwise (a port in use, a device missing)
BAD_INPUT, SETUP_FAILED = 2, 1
#: the nodes whose setup() completed (the ones teardown() is for)
_set_up: weakref.WeakSet[Node] = weakref.WeakSet()


def run_process(node: Node) -> int:
    """As a process: open the session, set up, serve until stopped, tear down, close.
    Returns the exit code: 0 after a stop, 2 or 1 when ``setup`` failed on its input or
    otherwise (logged as one clear error line naming the service; the traceback only at
    CF_LOG=DEBUG)."""
    from services.runtime.bus import Bus
    from services.runtime.session import open_session

    zcfg = node.stack.zenoh
    with open_session(zcfg, node.service) as session:
        bus = Bus(session, node.vehicle, node.stats, shm=zcfg.shm)
        driver = ThreadDriver(node.clock, node._callback_failed, node.health, node.stop_event)
        try:
            try:
                _start(node, bus, driver)
            except Exception as e:
                node.log.error("%s cannot start: %s", node.service, describe_error(e),
                               exc_info=node.log.isEnabledFor(logging.DEBUG))
                return BAD_INPUT if isinstance(e, ValueError) else SETUP_FAILED
            settle_heap()
            driver.serve()
            driver.drain(DRAIN_ON_STOP_S)
        finally:
            finish(node)
    return 0


def settle_heap() -> None:
    """Before a process serves: collect once, then freeze what setup left (gc.freeze) so the
    cyclic collector never scans it again. A full collection of a node's start-up heap
    (numpy, zenoh, pymavlink, the cores' designs) holds the GIL for several ms (bench_chain's
    tracer saw 12 ms of CPU in the bridge, 8-12 ms in other processes of the stack): one in
    flight would stall the worker past a setpoint's budget L. Only for a process: a lockstep
    stack's nodes share their process with other flights, whose heaps would never be freed."""
    gc.collect()
    gc.freeze()


def describe_error(e: BaseException) -> str:
    """One line for an error: the project's own errors say it all; others get their type."""
    text = str(e) or repr(e)
    return text if isinstance(e, (ValueError, OSError, RuntimeError)) else f"{type(e).__name__}: {text}"


def start_lockstep(node: Node, network: Any, executor: Any) -> None:
    """In lockstep: a LocalBus on ``network``, served by ``executor``; stats and health on
    the stack clock."""
    from services.runtime.local_bus import LocalBus

    node.lockstep = True
    node.clock = clock = executor.clock
    node.stats = Stats(lambda: clock.now_ns() / 1e9)
    node.health = HealthState(node.service, node.stats, lambda: clock.now_ns() / 1e9, lockstep=True)
    _start(node, LocalBus(network, node.vehicle, node.stats), LockstepDriver(executor, node._callback_failed))


def _start(node: Node, bus: Any, driver: Any) -> None:
    node.bus, node._driver = bus, driver
    _declare_runtime_topics(node)
    node.setup()
    _set_up.add(node)   # teardown() only for a node whose setup() completed
    # alive only once every input is subscribed: whoever waits for the token may publish to us
    node._token = bus.declare_alive(node.service)
    node.health.state = "running"
    driver.start_health(node.stack.health_period_s, node._publish_health)


def finish(node: Node) -> None:
    """Tear down (only what setup made: nothing when setup raised), close the node's
    watchers, undeclare its token, close its bus."""
    if node.bus is None:  # never started
        return
    node.health.state = "stopping"
    try:
        if node in _set_up:
            _set_up.discard(node)
            node.teardown()
    finally:
        for w in node._watchers:
            w.close()
        node._undeclare_token()
        node.bus.close()


def _declare_runtime_topics(node: Node) -> None:
    if not node.lockstep and isinstance(node.clock, SteppedClock):
        clock, driver = node.clock, node._driver

        def on_tick(tick: ClockTick) -> None:
            clock.advance_to(tick.stamp_ns)
            driver.wake()

        node.bus.subscribe(ClockTick, on_tick)
    node._health_pub = node.bus.publisher("health/{service}", node.service)
    node._reply_pub = node.bus.publisher("cmd/{service}/reply", node.service)
    node.subscribe("cmd/{service}", node._commands.on_message, service=node.service)
