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

import logging
from collections.abc import Callable
from typing import Any

from schemas.codec import Codec, codec_for
from schemas.messages import Message
from schemas.topics import Topic, topic_for
from services.runtime.liveliness import alive_key
from services.runtime.local_network import LocalNetwork, key_matches  # noqa: F401 (re-exported)
from services.runtime.ratelog import RateLimitedLog
from services.runtime.stats import Stats, TopicCounter

log = logging.getLogger(__name__)
_ratelog = RateLimitedLog(log, 1.0)


class Publisher:
    """Typed publisher of one topic on the LocalNetwork. ``put`` sets ``msg.seq``."""

    def __init__(self, bus: LocalBus, topic: Topic, service: str = "") -> None:
        self.topic = topic
        self.key = topic.key(bus.vehicle, service)
        self._route = bus.network.route(self.key)
        self._counter = bus.stats.counter(self.key, "out")
        self._check: Codec[Any] | None = codec_for(topic.type) if bus.network.check_encoding else None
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

    @property
    def matched(self) -> bool:
        """True when at least one subscription receives this key (a node may skip computing
        an output nobody reads)."""
        return bool(self._route.sinks)

    def undeclare(self) -> None:
        """Nothing to release in-process."""


class Subscription:
    """A typed subscription on the LocalNetwork; ``sink(msg)`` runs inside ``put``."""

    def __init__(self, bus: LocalBus, topic: Topic, sink: Callable[[Any], object], service: str = "",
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

    def subscribe(self, what: type | str | Topic, sink: Callable[[Any], object],
                  service: str = "", key: str | None = None) -> Subscription:
        s = Subscription(self, topic_for(what), sink, service, key)
        self._entities.append(s)
        return s

    def tap_all(self, sink: Callable[[str, Any], None], pattern: str = "") -> int:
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
