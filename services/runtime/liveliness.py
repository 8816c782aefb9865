"""Liveliness tokens ``cf/<vehicle>/alive/<service>`` and a watcher of them (DESIGN.md §4).

A token lives as long as its session: when a process dies, or closes its session,
every watcher gets a DELETE at once (on a clean exit) or when Zenoh's lease expires.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import zenoh

log = logging.getLogger(__name__)


def alive_key(vehicle: str, service: str = "*") -> str:
    return f"cf/{vehicle}/alive/{service}"


def declare_alive(session: zenoh.Session, vehicle: str, service: str) -> zenoh.LivelinessToken:
    """Declare this process's token; undeclare it (or close the session) at shutdown."""
    return session.liveliness().declare_token(alive_key(vehicle, service))


class LivelinessWatcher:
    """Tracks which services of a vehicle are alive.

    ``on_change(service, alive)`` is called on a Zenoh thread for every appearance and
    disappearance (including tokens present when the watcher starts); keep it short.
    """

    def __init__(self, session: zenoh.Session, vehicle: str,
                 on_change: Callable[[str, bool], None] | None = None) -> None:
        self.vehicle = vehicle
        self._on_change = on_change
        self._alive: set[str] = set()
        self._lock = threading.Condition()
        self._sub: zenoh.Subscriber | None = session.liveliness().declare_subscriber(
            alive_key(vehicle), self._on_sample, history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        service = str(sample.key_expr).rsplit("/", 1)[-1]
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            (self._alive.add if alive else self._alive.discard)(service)
            self._lock.notify_all()
        log.info("liveliness: %s %s", service, "appeared" if alive else "disappeared")
        if self._on_change is not None:
            try:
                self._on_change(service, alive)
            except Exception as e:
                log.error("liveliness callback failed: %r", e)

    def alive(self) -> set[str]:
        with self._lock:
            return set(self._alive)

    def wait_for(self, service: str, alive: bool = True, timeout_s: float = 5.0) -> bool:
        """Block until ``service`` is (or is no longer) alive; False on timeout."""
        with self._lock:
            return self._lock.wait_for(lambda: (service in self._alive) == alive, timeout_s)

    def close(self) -> None:
        """Stop watching (a second call does nothing)."""
        sub, self._sub = self._sub, None
        if sub is not None:
            sub.undeclare()
