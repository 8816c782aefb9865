"""`contractflight mocap` as a process on libmotioncapture's own "mock" system (the only system
that runs without a mocap server; it delivers a frame every 10 ms and no rigid body): the node
connects, counts the frames on its health and flags the missing body; so does VRPN towards an
address nobody serves."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from schemas.messages import Health
from schemas.stack import ZenohConfig
from services.runtime.bus import Bus
from services.runtime.session import open_session
from tests.procs import free_endpoint, running

pytest.importorskip("motioncapture", reason="the motioncapture package (pip install motioncapture)")
VEHICLE = "mocaptest"


def health_of(tmp_path: Path, toml: str, ep: str, wait_s: float = 20.0) -> list[Health]:
    cfg = tmp_path / "mocap.toml"
    cfg.write_text(toml)
    seen: list[Health] = []
    with running("router", "--listen", ep, "--vehicle", VEHICLE), \
            open_session(ZenohConfig(connect=[ep])) as session:
        bus = Bus(session, VEHICLE)
        bus.subscribe("health/{service}", seen.append, service="mocap")
        with running("mocap", "--config", str(cfg), "--connect", ep, "--vehicle", VEHICLE):
            end = time.monotonic() + wait_s
            while time.monotonic() < end and len(seen) < 4:
                time.sleep(0.2)
        bus.close()
    return seen


def test_the_mock_system_gives_frames_and_the_missing_body_is_flagged(tmp_path: Path):
    seen = health_of(tmp_path, 'system = "mock"\nrigid_body = "v1"\n', free_endpoint())
    assert len(seen) >= 3, seen
    last = seen[-1]
    frames = next(t for t in last.topics if t.key == "frames")
    assert frames.count > 50, frames            # ~100 Hz from the mock
    assert "body_missing" in last.flags and "disconnected" not in last.flags, last


def test_a_vrpn_server_that_is_not_there_shows_as_frames_without_the_body(tmp_path: Path):
    """libmotioncapture's VRPN client connects without error to an address nobody serves and
    returns from waitForNextFrame with no rigid body: the node cannot tell an absent server
    from an absent body, so `body_missing` is the signal (docs/real-vehicle.md)."""
    seen = health_of(tmp_path, 'system = "vrpn"\nhostname = "127.0.0.1:1"\n', free_endpoint(), wait_s=12.0)
    assert seen, "no health"
    last = seen[-1]
    assert "body_missing" in last.flags and "disconnected" not in last.flags, last
    assert next(t for t in last.topics if t.key == "vo/estimate" or t.key.endswith("/vo/estimate")).count == 0
