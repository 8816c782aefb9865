"""The wire of an in-process stack (services/runtime/local_bus.py): routes from plain keys
to sinks, with Zenoh's key expressions for subscriptions (``*`` one chunk, ``**`` any
number of chunks), and liveliness tokens seen synchronously by their watchers.

Each route keeps its sinks as a tuple rebuilt when a subscription comes or goes (copy on
write), in subscription order, so a put is one loop over a tuple.
"""
from __future__ import annotations

import functools
import itertools
import logging
from collections.abc import Callable
from typing import Any

from services.runtime.stats import TopicCounter

log = logging.getLogger(__name__)


def key_matches(pattern: str, key: str) -> bool:
    """Zenoh key-expression match of a plain ``key``: ``*`` is one chunk, ``**`` any chunks."""
    return _chunks_match(pattern.split("/"), key.split("/"))


def _chunks_match(pat: list[str], key: list[str]) -> bool:
    if not pat:
        return not key
    if pat[0] == "**":
        return any(_chunks_match(pat[1:], key[i:]) for i in range(len(key) + 1))
    return bool(key) and pat[0] in ("*", key[0]) and _chunks_match(pat[1:], key[1:])


class _Route:
    """The subscribers of one plain key, as a tuple rebuilt on change (copy on write)."""

    __slots__ = ("key", "sinks", "entries")

    def __init__(self, key: str) -> None:
        self.key = key
        self.entries: list[tuple[int, TopicCounter, Callable[[Any], object]]] = []
        self.sinks: tuple[tuple[TopicCounter, Callable[[Any], object]], ...] = ()

    def add(self, order: int, counter: TopicCounter, sink: Callable[[Any], object]) -> None:
        self.entries.append((order, counter, sink))
        self.entries.sort(key=lambda e: e[0])
        self.sinks = tuple((c, s) for _, c, s in self.entries)

    def remove(self, order: int) -> None:
        self.entries = [e for e in self.entries if e[0] != order]
        self.sinks = tuple((c, s) for _, c, s in self.entries)


class _Wild:
    """A subscription whose key is a pattern; ``with_key`` taps get (key, msg)."""

    __slots__ = ("order", "pattern", "counter", "sink", "with_key")

    def __init__(self, order: int, pattern: str, counter: TopicCounter, sink: Callable, with_key: bool) -> None:
        self.order, self.pattern, self.counter, self.sink, self.with_key = order, pattern, counter, sink, with_key

    def sink_for(self, key: str) -> Callable[[Any], object]:
        return functools.partial(self.sink, key) if self.with_key else self.sink


class LocalNetwork:
    """Routes and liveliness of one in-process stack (shared by its LocalBuses).

    check_encoding: every put also encodes the message with its type's codec, so that a
    message the Zenoh bus could not send fails here too (for tests; it costs the encode).
    """

    def __init__(self, check_encoding: bool = False) -> None:
        self.check_encoding = check_encoding
        self._routes: dict[str, _Route] = {}
        self._wild: dict[int, _Wild] = {}
        self._order = itertools.count()
        self._tokens: dict[str, int] = {}                 # alive key -> declared tokens
        self._watchers: dict[int, tuple[str, Callable[[str, bool], None]]] = {}

    def route(self, key: str) -> _Route:
        r = self._routes.get(key)
        if r is None:
            r = self._routes[key] = _Route(key)
            for w in self._wild.values():
                if key_matches(w.pattern, key):
                    r.add(w.order, w.counter, w.sink_for(key))
        return r

    def attach(self, key: str, counter: TopicCounter, sink: Callable, with_key: bool = False) -> int:
        """Add a sink for ``key`` (plain or pattern); returns its id for ``detach``."""
        order = next(self._order)
        if "*" not in key and not with_key:
            self.route(key).add(order, counter, sink)
            return order
        w = self._wild[order] = _Wild(order, key, counter, sink, with_key)
        for r in self._routes.values():
            if key_matches(key, r.key):
                r.add(order, counter, w.sink_for(r.key))
        return order

    def detach(self, order: int) -> None:
        self._wild.pop(order, None)
        for r in self._routes.values():
            r.remove(order)

    # ---- liveliness (synchronous) -------------------------------------------------------
    def declare_token(self, key: str) -> None:
        self._tokens[key] = self._tokens.get(key, 0) + 1
        if self._tokens[key] == 1:
            self._notify(key, True)

    def undeclare_token(self, key: str) -> None:
        left = self._tokens.get(key, 0) - 1
        if left > 0:
            self._tokens[key] = left
        elif key in self._tokens:
            del self._tokens[key]
            self._notify(key, False)

    def watch(self, pattern: str, on_change: Callable[[str, bool], None]) -> int:
        order = next(self._order)
        self._watchers[order] = (pattern, on_change)
        for key in list(self._tokens):                    # history: tokens already there
            if key_matches(pattern, key):
                _call_watcher(on_change, key, True)
        return order

    def unwatch(self, order: int) -> None:
        self._watchers.pop(order, None)

    def alive(self, pattern: str) -> set[str]:
        return {k.rsplit("/", 1)[-1] for k in self._tokens if key_matches(pattern, k)}

    def _notify(self, key: str, alive: bool) -> None:
        for pattern, on_change in list(self._watchers.values()):
            if key_matches(pattern, key):
                _call_watcher(on_change, key, alive)


def _call_watcher(on_change: Callable[[str, bool], None], key: str, alive: bool) -> None:
    try:
        on_change(key.rsplit("/", 1)[-1], alive)
    except Exception as e:
        log.error("liveliness callback failed: %r", e)
