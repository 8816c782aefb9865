"""The in-process transport: the Bus API without Zenoh, for a lockstep stack (DESIGN.md §4).

A ``LocalNetwork`` is the "wire" of one stack: routes from key to subscribers and the
liveliness tokens. Each node gets its own ``LocalBus`` on it (own stats, like its own
session). ``Publisher.put`` hands the very Struct to every matching subscriber's sink
synchronously, in subscription order: no encode, no decode, no lock. Messages are
immutable once put (a sink must not change them; a publisher must not put one twice).

Keys follow Zenoh's key expressions: a subscription may use ``*`` (one chunk) and
``**`` (any number of chunks); publishers use plain keys. Liveliness is synchronous: a
declared token is seen by every watcher at once, an undeclared one at once too.
"""
from __future__ import annotations

import functools
import itertools
import logging
from typing import Any, Callable

from schemas.codec import codec_for
from schemas.messages import Message
from schemas.topics import Topic, topic_for
from services.runtime.liveliness import alive_key
from services.runtime.ratelog import RateLimitedLog
from services.runtime.stats import Stats, TopicCounter

log = logging.getLogger(__name__)
_ratelog = RateLimitedLog(log, 1.0)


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
        self.entries: list[tuple[int, TopicCounter, Callable[[Any], None]]] = []
        self.sinks: tuple[tuple[TopicCounter, Callable[[Any], None]], ...] = ()

    def add(self, order: int, counter: TopicCounter, sink: Callable[[Any], None]) -> None:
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

    def sink_for(self, key: str) -> Callable[[Any], None]:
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


class Publisher:
    """Typed publisher of one topic on the LocalNetwork. ``put`` sets ``msg.seq``."""

    def __init__(self, bus: "LocalBus", topic: Topic, service: str = "") -> None:
        self.topic = topic
        self.key = topic.key(bus.vehicle, service)
        self._route = bus.network.route(self.key)
        self._counter = bus.stats.counter(self.key, "out")
        self._check = codec_for(topic.type) if bus.network.check_encoding else None
        self.seq = 0

    def put(self, msg: Message) -> None:
        msg.seq = self.seq
        self.seq += 1
        if self._check is not None:
            self._check.encode(msg)   # raises, as the Zenoh publisher would
        self._counter.count += 1
        for counter, sink in self._route.sinks:
            counter.count += 1
            try:
                sink(msg)
            except Exception as e:  # as on Zenoh: a failing sink never fails the publisher
                counter.drops += 1
                _ratelog.error(self.key + "/sink", "sink for %s failed: %r", self.key, e)

    def undeclare(self) -> None:
        """Nothing to release in-process."""


class Subscription:
    """A typed subscription on the LocalNetwork; ``sink(msg)`` runs inside ``put``."""

    def __init__(self, bus: "LocalBus", topic: Topic, sink: Callable[[Message], None], service: str = "",
                 key: str | None = None) -> None:
        self.topic = topic
        self.key = key or topic.key(bus.vehicle, service)
        self.counter: TopicCounter = bus.stats.counter(self.key, "in")
        self._network = bus.network
        self._id = bus.network.attach(self.key, self.counter, sink)

    def undeclare(self) -> None:
        self._network.detach(self._id)


class LivelinessToken:
    def __init__(self, network: LocalNetwork, key: str) -> None:
        self._network, self._key, self._live = network, key, True
        network.declare_token(key)

    def undeclare(self) -> None:
        if self._live:
            self._live = False
            self._network.undeclare_token(self._key)


class LivelinessWatcher:
    """Which services of a vehicle hold a token; ``on_change`` is called synchronously."""

    def __init__(self, network: LocalNetwork, vehicle: str,
                 on_change: Callable[[str, bool], None] | None = None) -> None:
        self._network, self._pattern = network, alive_key(vehicle)
        self._id = network.watch(self._pattern, on_change or (lambda s, a: None))

    def alive(self) -> set[str]:
        return self._network.alive(self._pattern)

    def close(self) -> None:
        self._network.unwatch(self._id)


class LocalBus:
    """The Bus API on a LocalNetwork, for one node (its own stats)."""

    def __init__(self, network: LocalNetwork, vehicle: str, stats: Stats | None = None) -> None:
        self.network = network
        self.vehicle = vehicle
        self.stats = stats or Stats()
        self._entities: list[Subscription | LivelinessToken | LivelinessWatcher] = []

    def publisher(self, what: type | str | Topic, service: str = "") -> Publisher:
        return Publisher(self, topic_for(what), service)

    def subscribe(self, what: type | str | Topic, sink: Callable[[Message], None],
                  service: str = "", key: str | None = None) -> Subscription:
        s = Subscription(self, topic_for(what), sink, service, key)
        self._entities.append(s)
        return s

    def tap_all(self, sink: Callable[[str, Message], None], pattern: str = "") -> int:
        """``sink(key, msg)`` for every message of this vehicle (or ``pattern``); returns an id."""
        counter = self.stats.counter(pattern or f"cf/{self.vehicle}/**", "in")
        return self.network.attach(pattern or f"cf/{self.vehicle}/**", counter, sink, with_key=True)

    def declare_alive(self, service: str) -> LivelinessToken:
        token = LivelinessToken(self.network, alive_key(self.vehicle, service))
        self._entities.append(token)
        return token

    def watch_liveliness(self, on_change: Callable[[str, bool], None]) -> LivelinessWatcher:
        w = LivelinessWatcher(self.network, self.vehicle, on_change)
        self._entities.append(w)
        return w

    def close(self) -> None:
        for e in reversed(self._entities):
            if isinstance(e, LivelinessWatcher):
                e.close()
            else:
                e.undeclare()
        self._entities.clear()
