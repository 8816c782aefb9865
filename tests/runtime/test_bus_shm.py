"""The bus's shared-memory pool: sized from the first frame, and its buffers reused, so
frames keep going through SHM long after the pool's size in frames has been published
(with Zenoh's JustAlloc policy the pool was spent after its first fill and every later
frame went as plain bytes)."""
from __future__ import annotations

import json
import threading

import pytest
import zenoh

from schemas.messages import CameraFrame
from services.runtime.bus import SHM_POOL_PAYLOADS, Bus
from services.runtime.selfcheck import free_port

N_FRAMES = 6 * SHM_POOL_PAYLOADS


def _config(endpoint: str, listen: bool) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "true")
    conf.insert_json5("listen/endpoints" if listen else "connect/endpoints", json.dumps([endpoint]))
    return conf


@pytest.fixture
def two_sessions():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(_config(endpoint, True)) as a, zenoh.open(_config(endpoint, False)) as b:
        yield a, b


def test_frames_keep_going_through_shared_memory_after_the_pool_has_been_filled(two_sessions):
    publisher_session, subscriber_session = two_sessions
    received: list[bool] = []      # per frame: did it arrive in shared memory
    done = threading.Semaphore(0)

    def on_sample(sample: zenoh.Sample) -> None:
        received.append(sample.payload.as_shm() is not None)
        done.release()

    sub = subscriber_session.declare_subscriber("cf/v1/camera/frame", on_sample)
    bus = Bus(publisher_session, "v1")
    pub = bus.publisher(CameraFrame)
    for _ in range(200):                       # until the subscription has reached the publisher
        if pub.matched:
            break
        threading.Event().wait(0.02)
    assert pub.matched
    for _ in range(N_FRAMES):                  # one at a time: each released before the next
        pub.put(CameraFrame(width=640, height=480, step=640, data=bytes(640 * 480)))
        assert done.acquire(timeout=10.0)
    assert len(received) == N_FRAMES and all(received)
    sub.undeclare()
    bus.close()
