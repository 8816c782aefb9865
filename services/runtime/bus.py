"""Typed publish/subscribe over a Zenoh session (DESIGN.md §4).

``Bus.publisher(StateEstimate)`` encodes with the type's one codec and publishes on
``cf/<vehicle>/state/estimate`` with the QoS of its class; ``Bus.subscribe(...)``
decodes once, in the Zenoh callback, and hands the typed message to a sink that must
not block (the node's inbox). Undecodable payloads are dropped, counted per topic and
logged at most once per second.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from schemas.codec import Codec, DecodeError, codec_for
from schemas.messages import Message
from schemas.topics import QoS, Topic, match_key, topic_for
from services.runtime.liveliness import LivelinessWatcher, declare_alive
from services.runtime.ratelog import RateLimitedLog
from services.runtime.stats import Stats, TopicCounter

log = logging.getLogger(__name__)
_ratelog = RateLimitedLog(log, 1.0)

#: QoS class -> declare_publisher settings (DESIGN.md §4: setpoints and contracts
#: reliable, express, high priority; frames best effort, dropped when congested).
_PUBLISHER_QOS: dict[QoS, dict[str, Any]] = {
    QoS.CONTROL: dict(reliability=zenoh.Reliability.RELIABLE, express=True,
                      priority=zenoh.Priority.REAL_TIME, congestion_control=zenoh.CongestionControl.BLOCK),
    QoS.STATE: dict(reliability=zenoh.Reliability.RELIABLE, express=True,
                    priority=zenoh.Priority.INTERACTIVE_HIGH, congestion_control=zenoh.CongestionControl.DROP),
    QoS.FRAME: dict(reliability=zenoh.Reliability.BEST_EFFORT, express=False,
                    priority=zenoh.Priority.DATA, congestion_control=zenoh.CongestionControl.DROP),
    QoS.STATUS: dict(reliability=zenoh.Reliability.BEST_EFFORT, express=False,
                     priority=zenoh.Priority.BACKGROUND, congestion_control=zenoh.CongestionControl.DROP),
}

#: payloads at least this large go through shared memory when the session has it
SHM_MIN_BYTES = 64 * 1024
#: the pool holds this many payloads of the size of the first one that uses it (a frame
#: buffer is free again once every subscriber's callback has copied it out; more in flight
#: than this go as plain bytes)
SHM_POOL_PAYLOADS = 8
_PAGE_BYTES = 4096


class Publisher:
    """Typed publisher of one topic. ``put`` sets ``msg.seq`` from its own counter."""

    def __init__(self, bus: Bus, topic: Topic, service: str = "") -> None:
        self.topic = topic
        self.key = topic.key(bus.vehicle, service)
        self._codec: Codec[Any] = codec_for(topic.type)
        self._pub = bus.session.declare_publisher(self.key, **_PUBLISHER_QOS[topic.qos])
        self._counter = bus.stats.counter(self.key, "out")
        self._bus = bus if topic.qos is QoS.FRAME else None
        self.seq = 0

    def put(self, msg: Message) -> None:
        msg.seq = self.seq
        self.seq += 1
        payload = self._codec.encode(msg)
        if self._bus is not None and len(payload) >= SHM_MIN_BYTES:
            payload = self._to_shm(payload)
        self._pub.put(payload)
        self._counter.count += 1

    def _to_shm(self, payload: bytes) -> Any:
        assert self._bus is not None
        pool = self._bus.shm_pool(len(payload))
        if pool is None:
            return payload
        try:   # reuse the buffers every subscriber has released (garbage collection)
            buf = pool.provider.alloc(len(payload), pool.policy)
        except Exception:  # pool exhausted: plain bytes still work
            return payload
        buf[:] = payload
        return buf

    @property
    def matched(self) -> bool:
        """True when Zenoh knows of at least one subscriber matching this key."""
        status: Any = self._pub.matching_status   # a MatchingStatus (the stub says bool)
        return bool(status.matching)

    def undeclare(self) -> None:
        self._pub.undeclare()


def decode_counted(codec, counter: TopicCounter, payload: bytes, key: str) -> Message | None:
    """Decode one payload; count it, or count and log (rate-limited) a decode error."""
    try:
        msg = codec.decode(payload)
    except DecodeError as e:
        counter.decode_errors += 1
        _ratelog.warning(key, "dropped undecodable payload on %s: %s", key, e)
        return None
    counter.count += 1
    return msg


class Subscription:
    """A typed subscription; ``sink(msg)`` is called on a Zenoh thread and must not block."""

    def __init__(self, bus: Bus, topic: Topic, sink: Callable[[Any], object], service: str = "",
                 key: str | None = None) -> None:
        self.topic = topic
        self.key = key or topic.key(bus.vehicle, service)
        self._codec: Codec[Any] = codec_for(topic.type)
        self._sink = sink
        self.counter: TopicCounter = bus.stats.counter(self.key, "in")
        self._sub = bus.session.declare_subscriber(self.key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        msg = decode_counted(self._codec, self.counter, sample.payload.to_bytes(), self.key)
        if msg is None:
            return
        try:
            self._sink(msg)
        except Exception as e:  # a sink must never kill the Zenoh thread
            self.counter.drops += 1
            _ratelog.error(self.key + "/sink", "sink for %s failed: %r", self.key, e)

    def undeclare(self) -> None:
        self._sub.undeclare()


class Bus:
    """Typed pub/sub for one vehicle on one session."""

    def __init__(self, session: zenoh.Session, vehicle: str, stats: Stats | None = None,
                 shm: bool = True) -> None:
        self.session = session
        self.vehicle = vehicle
        self.stats = stats or Stats()
        self._shm = shm
        self._shm_pool: ShmPool | None = None
        self._shm_lock = threading.Lock()
        self._entities: list[Any] = []   # Publisher, Subscription, a tap's subscriber

    def shm_pool(self, payload_bytes: int) -> ShmPool | None:
        """The shared-memory pool, made by the first large frame put (None when off or
        unavailable), sized for SHM_POOL_PAYLOADS payloads of its size: a process that
        publishes no frames has none, and one that does pays for its frame size only."""
        if not self._shm:
            return None
        with self._shm_lock:
            if self._shm_pool is None:
                self._shm_pool = _make_shm_pool(SHM_POOL_PAYLOADS * payload_bytes)
                self._shm = self._shm_pool is not None
            return self._shm_pool

    def publisher(self, what: type | str | Topic, service: str = "") -> Publisher:
        p = Publisher(self, topic_for(what), service)
        self._entities.append(p)
        return p

    def subscribe(self, what: type | str | Topic, sink: Callable[[Any], object],
                  service: str = "", key: str | None = None) -> Subscription:
        s = Subscription(self, topic_for(what), sink, service, key)
        self._entities.append(s)
        return s

    def tap_all(self, sink: Callable[[str, Any], None], pattern: str = "") -> Any:
        """``sink(key, msg)`` on a Zenoh thread for every message of a registered topic of this
        vehicle (or on ``pattern``), decoded with its topic's codec (as LocalBus.tap_all)."""
        pattern = pattern or f"cf/{self.vehicle}/**"
        counter = self.stats.counter(pattern, "in")

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            parsed = match_key(key)
            if parsed is None:
                return
            msg = decode_counted(codec_for(parsed[1].type), counter, sample.payload.to_bytes(), key)
            if msg is not None:
                try:
                    sink(key, msg)
                except Exception as e:  # a sink must never kill the Zenoh thread
                    counter.drops += 1
                    _ratelog.error(pattern + "/sink", "tap on %s failed: %r", pattern, e)

        sub = self.session.declare_subscriber(pattern, on_sample)
        self._entities.append(sub)
        return sub

    def declare_alive(self, service: str) -> zenoh.LivelinessToken:
        """This node's token ``cf/<vehicle>/alive/<service>`` (``.undeclare()`` at shutdown)."""
        return declare_alive(self.session, self.vehicle, service)

    def watch_liveliness(self, on_change: Callable[[str, bool], None]) -> LivelinessWatcher:
        """``on_change(service, alive)`` on a Zenoh thread for this vehicle's tokens."""
        return LivelinessWatcher(self.session, self.vehicle, on_change)

    def close(self) -> None:
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except Exception:
                pass
        self._entities.clear()


class ShmPool:
    """A Zenoh shared-memory provider and the allocation policy its buffers are taken with."""

    def __init__(self, provider: Any, policy: Any) -> None:
        self.provider = provider
        self.policy = policy


def _make_shm_pool(size_bytes: int) -> ShmPool | None:
    """A shared-memory pool of size_bytes rounded up to whole pages (Zenoh touches every page
    at creation: its size is resident at once), or None when shared memory is unavailable."""
    size = -(-size_bytes // _PAGE_BYTES) * _PAGE_BYTES
    try:
        import zenoh.shm

        return ShmPool(zenoh.shm.ShmProvider.default_backend(size), zenoh.shm.GarbageCollect())
    except Exception as e:
        log.info("shared memory unavailable, frames go as plain bytes: %s", e)
        return None
