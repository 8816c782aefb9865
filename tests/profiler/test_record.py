"""`contractflight record` (services/recorder/node.py) as the profiler's data set recorder:
in lockstep, every message the bus carries is written and flight_replay reads the flight
back exactly; as a real process on a real Zenoh session, what reaches it is written whole
and the file closes on SIGTERM.
(Frames are best-effort on Zenoh: a loaded machine may drop some, so the process test
compares the file with what was sent, not with a count.)"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from schemas.codec import codec_for
from schemas.image import frame_to_image, image_to_frame
from schemas.messages import AttitudeSample, CameraFrame, GroundTruth, Health, ImuSample, Message, RangeSample
from schemas.stack import StackConfig
from schemas.topics import topic_for
from services.profiler.dataset import read_records
from services.profiler.flight_replay import load_flight
from services.recorder.node import RecordConfig, RecorderNode
from services.runtime.lockstep import LockstepStack
from services.sim.camera_render import CameraRenderConfig, GroundCamera
from tests.bus_probe import BusProbe, wait_running
from tests.procs import spawn, stop

LEVEL_Q = (1.0, 0.0, 0.0, 0.0)
TOPICS = ("sim/camera", "sim/camera_info", "fcu/imu", "fcu/attitude", "fcu/range", "sim/truth")
N_FRAMES, IMU_PER_FRAME = 30, 4


def _camera() -> GroundCamera:
    return GroundCamera(CameraRenderConfig(width_px=320, height_px=240, cx_px=159.5, cy_px=119.5))


def _flight(camera: GroundCamera, t0_ns: int) -> list[tuple[str, Message]]:
    """(topic, message) of a 1.5 s flight north at 0.2 m/s, in publication order."""
    out: list[tuple[str, Message]] = [("sim/camera_info", camera.camera_info())]
    for k in range(N_FRAMES):
        stamp, p = t0_ns + k * 50_000_000, (0.01 * k, 0.0, -1.0)
        out += [("fcu/imu", ImuSample(stamp_ns=stamp + j, accel_mps2=(0.0, 0.0, -9.81), gyro_radps=(0.0, 0.0, 0.0)))
                for j in range(IMU_PER_FRAME)]
        out += [("fcu/attitude", AttitudeSample(stamp_ns=stamp, q_wxyz=LEVEL_Q)),
                ("fcu/range", RangeSample(stamp_ns=stamp, distance_m=1.0)),
                ("sim/truth", GroundTruth(stamp_ns=stamp, position_ned_m=p, velocity_ned_mps=(0.2, 0.0, 0.0),
                                          q_wxyz=LEVEL_Q)),
                ("sim/camera", image_to_frame(camera.render(np.array(p), np.array(LEVEL_Q)), seq=k, stamp_ns=stamp))]
    return out


def _encoded(topic: str, msg) -> bytes:
    return codec_for(topic_for(topic).type).encode(msg)


def test_record_node_in_lockstep_writes_every_message_and_flight_replay_reads_it_back(tmp_path):
    out_file = tmp_path / "rec.mcap"
    camera = _camera()
    stack = LockstepStack(StackConfig(vehicle="lrec", clock="lockstep"))
    stack.add("record", RecorderNode(stack.stack, RecordConfig(out=str(out_file), topics=list(TOPICS)),
                                   clock=stack.clock))
    flight = _flight(camera, 1_000_000_000)
    with stack:
        pubs = {t: stack.bus.publisher(t) for t in TOPICS}
        for topic, msg in flight:
            if isinstance(msg, GroundTruth):
                stack.run_until(msg.stamp_ns)
            pubs[topic].put(msg)
        stack.run_for(0.1)
    written = [(t, _encoded(t, m)) for t, m in read_records(out_file)]
    assert written == [(t, _encoded(t, m)) for t, m in flight]
    replay = load_flight(out_file)
    assert len(replay.frames) == N_FRAMES and (replay.camera.width, replay.camera.height) == (320, 240)
    f = replay.frames[7]
    assert f.range_m == 1.0 and f.q_wxyz == LEVEL_Q
    np.testing.assert_allclose(f.truth_position_ned_m, (0.07, 0.0, -1.0))
    sent_frames = [m for _, m in flight if isinstance(m, CameraFrame)]
    np.testing.assert_array_equal(f.image, frame_to_image(sent_frames[7]))


def _received(h: Message) -> dict[str, int]:
    """Messages the recorder reports received (its Health), per recorded topic."""
    assert isinstance(h, Health)
    return {t.key.split("/", 2)[2]: t.count for t in h.topics
            if t.direction == "in" and t.key.split("/", 2)[2] in TOPICS}


def test_record_process_writes_what_reaches_it_and_closes_the_file_on_sigterm(tmp_path: Path):
    import time

    out_file = tmp_path / "rec.mcap"
    flight = _flight(_camera(), time.monotonic_ns())
    with BusProbe("vrec") as probe:
        health = probe.health("record")
        pubs = {t: probe.publisher(t) for t in TOPICS}
        proc = spawn("record", "--out", str(out_file), *(a for t in TOPICS for a in ("--topic", t)),
                     "--vehicle", "vrec", "--connect", probe.endpoint)
        try:
            wait_running(health, proc)
            n_health = len(health.messages())
            for topic, msg in flight:
                pubs[topic].put(msg)
            # done once two Health reports after the sending show the same counts
            assert health.wait_for(lambda hs: len(hs) >= n_health + 2 and _received(hs[-1]) == _received(hs[-2])
                                   and any(_received(hs[-1]).values()), 60.0), health.messages()[-1:]
            reported = _received(health.messages()[-1])
        finally:
            rc, _ = stop(proc)
    assert rc == 0, proc.stdout.read() if proc.stdout else rc
    sent = {(t, _encoded(t, m)) for t, m in flight}
    written = [(t, _encoded(t, m)) for t, m in read_records(out_file)]  # a torn file raises here
    assert set(written) <= sent, "only what was sent, each message whole"
    for topic in TOPICS:   # every message that reached it is in the file
        assert sum(t == topic for t, _ in written) >= reported.get(topic, 0), topic
