"""A test's own end of the bus: a listening Zenoh session that `contractflight` processes
connect to, typed publishers, message collectors stamped with their arrival time on the
stack clock (time.monotonic_ns), and waiting for a node's Health."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

from schemas.messages import Health, Message
from schemas.stack import ZenohConfig
from services.runtime.bus import Bus, Publisher
from services.runtime.session import open_session
from tests.procs import free_endpoint


class Collected:
    """Messages of one topic in arrival order with their arrival times [ns, monotonic]."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.items: list[tuple[int, Message]] = []

    def add(self, msg: Message) -> None:
        t = time.monotonic_ns()
        with self._lock:
            self.items.append((t, msg))

    def messages(self) -> list[Message]:
        with self._lock:
            return [m for _, m in self.items]

    def snapshot(self) -> list[tuple[int, Message]]:
        with self._lock:
            return list(self.items)

    def wait_for(self, pred: Callable[[list[Message]], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if pred(self.messages()):
                return True
            time.sleep(0.05)
        return pred(self.messages())


class BusProbe:
    """``with BusProbe("v9") as probe: spawn(..., "--connect", probe.endpoint)``."""

    def __init__(self, vehicle: str) -> None:
        self.vehicle = vehicle
        self.endpoint = free_endpoint()
        self.session = open_session(ZenohConfig(listen=[self.endpoint]))
        self.bus = Bus(self.session, vehicle, shm=False)

    def publisher(self, what) -> Publisher:
        return self.bus.publisher(what)

    def collect(self, what, service: str = "") -> Collected:
        out = Collected()
        self.bus.subscribe(what, out.add, service)
        return out

    def health(self, service: str) -> Collected:
        return self.collect("health/{service}", service)

    def put_raw(self, suffix: str, payload: bytes) -> None:
        self.session.put(f"cf/{self.vehicle}/{suffix}", payload)

    def close(self) -> None:
        self.bus.close()
        self.session.close()

    def __enter__(self) -> BusProbe:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def wait_running(health: Collected, proc, timeout_s: float = 30.0) -> Health:
    """The node's first Health (published after its setup, so its subscriptions exist)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msgs = health.messages()
        if msgs:
            last = msgs[-1]
            assert isinstance(last, Health), last
            return last
        if proc.poll() is not None:
            raise AssertionError(f"node exited with {proc.returncode}:\n{proc.stdout.read()}")
        time.sleep(0.05)
    raise AssertionError("node published no Health")
