"""`contractflight record` as a real process on a real Zenoh session: what it captures
from the bus, `flight_replay` reads back. The recorder is stopped once its health shows
every message received (no wall-clock duration)."""
from __future__ import annotations

import time

import numpy as np

from schemas.image import image_to_frame
from schemas.messages import AttitudeSample, GroundTruth, Health, ImuSample, RangeSample
from services.profiler.dataset import read_records
from services.profiler.flight_replay import load_flight
from services.sim.camera_render import CameraRenderConfig, GroundCamera
from tests.bus_probe import BusProbe, wait_running
from tests.procs import spawn, stop

LEVEL_Q = (1.0, 0.0, 0.0, 0.0)


def _received(healths: list[Health], suffix: str) -> int:
    """Messages the recorder's newest Health reports received on the topic ``*/suffix``."""
    if not healths:
        return 0
    return sum(t.count for t in healths[-1].topics if t.direction == "in" and t.key.endswith(suffix))


def test_record_captures_bus_traffic_that_flight_replay_reads_back(tmp_path):
    camera = GroundCamera(CameraRenderConfig(width_px=320, height_px=240, cx_px=159.5, cy_px=119.5))
    out_file = tmp_path / "rec.cfrec"
    n_frames, imu_per_frame = 30, 4
    images = []
    with BusProbe("vrec") as probe:
        health = probe.health("record")
        pubs = {t: probe.publisher(t) for t in ("sim/camera", "sim/camera_info", "fcu/imu", "fcu/attitude",
                                                "fcu/range", "sim/truth")}
        proc = spawn("record", "--out", str(out_file), "--vehicle", "vrec", "--connect", probe.endpoint)
        try:
            wait_running(health, proc)
            pubs["sim/camera_info"].put(camera.camera_info())
            for k in range(n_frames):
                stamp = time.monotonic_ns()
                p = (0.01 * k, 0.0, -1.0)
                for j in range(imu_per_frame):
                    pubs["fcu/imu"].put(ImuSample(stamp_ns=stamp + j, accel_mps2=(0.0, 0.0, -9.81),
                                                  gyro_radps=(0.0, 0.0, 0.0)))
                pubs["fcu/attitude"].put(AttitudeSample(stamp_ns=stamp, q_wxyz=LEVEL_Q))
                pubs["fcu/range"].put(RangeSample(stamp_ns=stamp, distance_m=1.0))
                pubs["sim/truth"].put(GroundTruth(stamp_ns=stamp, position_ned_m=p, velocity_ned_mps=(0.2, 0.0, 0.0),
                                                  q_wxyz=LEVEL_Q))
                images.append(camera.render(p, LEVEL_Q))
                pubs["sim/camera"].put(image_to_frame(images[-1], stamp_ns=stamp))
            assert health.wait_for(lambda hs: _received(hs, "fcu/imu") == n_frames * imu_per_frame
                                   and _received(hs, "sim/camera") == n_frames, 60.0), health.messages()[-1:]
        finally:
            rc, _ = stop(proc)
    assert rc == 0, proc.stdout.read()  # stopped by SIGTERM: the file is closed whole
    counts: dict[str, int] = {}
    for topic, _ in read_records(out_file):
        counts[topic] = counts.get(topic, 0) + 1
    assert counts == {"sim/camera_info": 1, "fcu/imu": n_frames * imu_per_frame, "fcu/attitude": n_frames,
                      "fcu/range": n_frames, "sim/truth": n_frames, "sim/camera": n_frames}, counts
    flight = load_flight(out_file)
    assert len(flight.frames) == n_frames
    assert (flight.camera.width, flight.camera.height) == (320, 240)
    f = flight.frames[7]
    assert f.image.shape == (240, 320) and f.range_m == 1.0
    np.testing.assert_allclose(f.truth_position_ned_m, (0.07, 0.0, -1.0))
    np.testing.assert_array_equal(f.image, images[7])
