"""`contractflight camera` as a real process on a real Zenoh session: ingest of a video
file written with cv2.VideoWriter, and of the sim camera topic, with dropped and late
frames counted in its Health. No wall-clock figure is asserted: the file's pacing rule is
tested on its own (next_file_frame_s), and sim frames are sent once the one before is
handled, so a loaded machine changes no count."""
from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
import tomli_w

from schemas.image import frame_to_image
from schemas.messages import CameraFrame, CameraInfo, Health, Message, TopicStats
from services.camera.video_source import next_file_frame_s
from services.sim.camera_render import GroundCamera
from tests.bus_probe import BusProbe, wait_running
from tests.procs import spawn, stop

LEVEL_Q = (1.0, 0.0, 0.0, 0.0)


def _topics(h: Message) -> list[TopicStats]:
    assert isinstance(h, Health)
    return h.topics


def _source_stats(health, source: str) -> TopicStats:
    return next(t for t in _topics(health.messages()[-1]) if t.key == f"source:{source}")


def test_camera_node_publishes_a_video_file_as_stamped_mono8_frames_with_camera_info(tmp_path):
    camera = GroundCamera()
    video = tmp_path / "flight.avi"
    n, fps = 30, 20.0
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), fps, (640, 480))
    for k in range(n):
        image = camera.render(np.array((0.02 * k, 0.0, -1.0)), np.array(LEVEL_Q))
        writer.write(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR))
    writer.release()
    cfg = tmp_path / "camera.toml"
    cfg.write_text(tomli_w.dumps({"source": str(video), "latency_s": 0.01, "width_px": 320}))
    with BusProbe("vcam") as probe:
        health = probe.health("camera")
        frames, infos = probe.collect("camera/frame"), probe.collect("camera/info")
        proc = spawn("camera", "--config", str(cfg), "--vehicle", "vcam", "--connect", probe.endpoint)
        try:
            wait_running(health, proc)  # the reader may start before the probe hears it: count from Health
            assert health.wait_for(lambda h: any(t.key == f"source:{video}" and t.count >= n for t in _topics(h[-1])),
                                   15.0), health.messages()[-1]
            time.sleep(1.2)  # one more Health after the last frame
            assert proc.poll() is None
        finally:
            rc, _ = stop(proc)
    assert rc == 0
    src = _source_stats(health, str(video))
    got = frames.snapshot()
    assert src.count == n
    assert len(got) <= src.count - src.drops
    assert len(got) >= 1, f"none of {n} frames published, {src.drops} dropped"
    f = got[-1][1]
    assert isinstance(f, CameraFrame)
    assert (f.width, f.height, f.step, f.encoding, len(f.data)) == (320, 240, 320, "mono8", 320 * 240)
    stamps = [m.stamp_ns for _, m in got]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    assert all(m.stamp_ns <= t for t, m in got), "exposure stamp after arrival"
    info = infos.messages()[-1]
    assert isinstance(info, CameraInfo)
    assert (info.width, info.height, info.rectified) == (320, 240, True)
    assert info.k[0] == 320.0  # no calibration: pinhole f = native width 640, halved by the downsize
    img = frame_to_image(f)
    assert img.shape == (240, 320)
    assert img.std() > 10, "a rendered ground, not a blank frame"
    print(f"camera file: {src.count} read, {src.drops} dropped, {len(got)} received")


def test_a_video_file_plays_at_its_frame_rate_and_does_not_race_after_a_stall():
    period = 0.05
    due = [0.0]
    for now in (0.0, 0.05, 0.10):                        # on time: one period apart
        due.append(next_file_frame_s(due[-1], now, period))
    assert due[1:] == pytest.approx([0.05, 0.10, 0.15])
    late = next_file_frame_s(due[-1], 1.0, period)       # after a 0.85 s stall: due at once,
    assert late == pytest.approx(0.95)
    assert next_file_frame_s(late, 1.0, period) == pytest.approx(1.0)  # then one period apart again


def test_camera_node_on_the_sim_topic_counts_frames_without_info_and_late_frames(tmp_path):
    camera = GroundCamera()
    cfg = tmp_path / "camera.toml"
    cfg.write_text(tomli_w.dumps({"source": "sim"}))
    with BusProbe("vsim") as probe:
        health = probe.health("camera")
        frames, infos = probe.collect("camera/frame"), probe.collect("camera/info")
        frame_pub, info_pub = probe.publisher("sim/camera"), probe.publisher("sim/camera_info")
        proc = spawn("camera", "--config", str(cfg), "--vehicle", "vsim", "--connect", probe.endpoint)
        try:
            wait_running(health, proc)
            image = camera.render(np.array((0.0, 0.0, -1.0)), np.array(LEVEL_Q))

            sent = [0]  # sim frames put so far

            def handled(count: int) -> bool:  # the node's own count of sim frames (Health, 1 Hz)
                return health.wait_for(lambda h: any(t.key == "source:sim" and t.count == count
                                                     for t in _topics(h[-1])), 30.0)

            def put(stamp_ns: int, published: int | None = None) -> None:
                """One sim frame; then wait until it is published (or, if dropped, counted)."""
                frame_pub.put(CameraFrame(stamp_ns=stamp_ns, width=640, height=480, step=640, data=image.tobytes()))
                sent[0] += 1
                if published is None:
                    assert handled(sent[0])
                else:
                    assert frames.wait_for(lambda m: len(m) == published, 30.0), published

            put(1_000)  # before any CameraInfo: dropped
            info_pub.put(camera.camera_info())
            assert infos.wait_for(lambda m: len(m) >= 1, 30.0)
            t0 = time.monotonic_ns()
            for k in range(10):
                put(t0 + k * 50_000_000, published=k + 1)
            put(t0 + 3 * 50_000_000)  # late: older than the last published frame
            for k in range(10, 15):
                put(t0 + k * 50_000_000, published=k + 1)
            assert handled(17)
            time.sleep(1.1)  # camera/info re-sent every second
            assert proc.poll() is None
        finally:
            rc, _ = stop(proc)
    assert rc == 0
    src = _source_stats(health, "sim")
    assert (src.count, src.drops) == (17, 2)
    stamps = [m.stamp_ns for m in frames.messages()]
    assert stamps == [t0 + k * 50_000_000 for k in range(15)]
    assert len(infos.messages()) >= 2
    last = infos.messages()[-1]
    assert isinstance(last, CameraInfo) and last.k == camera.camera_info().k
