"""docs/VO.md's walkthrough, run as a new user runs it: a video file and an autopilot
DataFlash log of the same flight (made by the project's renderer and a DataFlash writer:
tests/profiler/walkthrough_inputs.py) -> `profile import` (the clock offset found from
the image motion) -> `profile` -> a profile the MPC loads; the same flight as a PX4
ULog. And the truth paths: a recording + a motion-capture CSV on another clock (offset
from the body rates, checked against the tilt), a recording + the mocap node's
estimates (on the stack clock), and the refusals: a hover, a log of another flight, a
search window without the offset."""
from __future__ import annotations

import re

import msgspec
import numpy as np
import pytest
import tomli_w
from scipy.spatial.transform import Rotation

from schemas.profile import Knobs, load_profile
from services.mocap.config import MocapConfig
from services.mocap.core import MocapEstimator
from services.mpc.config import MpcConfig
from services.mpc.controller import ContractController
from services.profiler.dataset import DatasetWriter
from services.profiler.flight_replay import load_flight
from services.profiler.profile_cli import main
from services.profiler.profiler import ProfilerConfig
from tests.profiler.walkthrough_inputs import (
    FPS,
    flight,
    write_calibration,
    write_dataflash,
    write_pose_csv,
    write_ulog,
    write_video,
)

VIDEO_S, LOG_S, VIDEO_START_S = 8.0, 40.0, 17.35

pytestmark = pytest.mark.slow  # a rendered 8 s video, imports and a profile run: ~100 s at load 10


def _offset(text: str, which: str) -> tuple[float, float]:
    m = re.search(rf"{which}: clock offset ([-+0-9.]+) s .* correlation ([0-9.]+)", text)
    assert m, text
    return float(m.group(1)), float(m.group(2))


pytestmark = pytest.mark.slow  # each test runs the profiler over a recorded flight


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("walkthrough")
    traj = flight(seed=7)
    camera = write_video(d / "flight.avi", traj, VIDEO_S)
    write_calibration(d / "camera.toml", camera)
    write_dataflash(d / "flight.bin", traj, VIDEO_START_S, LOG_S)
    return d, traj


def _profile_config(path) -> None:
    cfg = ProfilerConfig(knobs=[Knobs(n_corners=30, pyramid_levels=2, klt_window_px=9),
                                Knobs(n_corners=150, pyramid_levels=3, klt_window_px=11)], compute_clock="model")
    path.write_text(tomli_w.dumps(msgspec.to_builtins(cfg)))


def test_walkthrough_video_and_dataflash_log_to_a_profile_the_mpc_loads(inputs, tmp_path, capsys):
    d, traj = inputs
    ds = tmp_path / "my-flight.mcap"
    assert main(["import", str(d / "flight.avi"), "--camera", str(d / "camera.toml"), "--log", str(d / "flight.bin"),
                 "--out", str(ds)]) == 0
    offset, corr = _offset(capsys.readouterr().out, "video")
    assert abs(offset - VIDEO_START_S) < 0.25 / FPS and corr > 0.95
    replay = load_flight(ds)
    assert len(replay.frames) == int(VIDEO_S * FPS)
    for f in replay.frames[::20]:  # each frame's truth is the log's pose at the frame's instant
        t = f.stamp_ns * 1e-9 - VIDEO_START_S
        assert np.abs(f.truth_position_ned_m - traj.position(t)).max() < 0.01
        assert abs(f.range_m + traj.position(t)[2]) < 0.05
    _profile_config(tmp_path / "profiler.toml")
    out = tmp_path / "my-camera.toml"
    assert main([str(ds), "--config", str(tmp_path / "profiler.toml"), "--name", "my-camera", "--out", str(out)]) == 0
    profile = load_profile(out)
    assert "recorded: my-flight.mcap" in profile.measurement.dataset
    assert profile.frame_period_s == pytest.approx(1 / FPS)
    for m in profile.modes:
        assert 0.001 < m.epsilon_m < 0.05, m
        assert 0 < m.delta_s < profile.frame_period_s
    controller = ContractController(MpcConfig(), profile)  # what the MPC node does with --profile
    assert [m.id for m in controller.modes] == [m.id for m in profile.usable_modes()]


def test_the_same_flight_logged_by_px4_as_a_ulog_aligns_the_same(inputs, tmp_path, capsys):
    pytest.importorskip("pyulog")   # the ulog extra
    d, traj = inputs
    write_ulog(tmp_path / "flight.ulg", traj, VIDEO_START_S, LOG_S)
    ds = tmp_path / "px4.mcap"
    assert main(["import", str(d / "flight.avi"), "--camera", str(d / "camera.toml"), "--log",
                 str(tmp_path / "flight.ulg"), "--out", str(ds)]) == 0
    offset, corr = _offset(capsys.readouterr().out, "video")
    assert abs(offset - VIDEO_START_S) < 0.25 / FPS and corr > 0.95
    f = load_flight(ds).frames[80]
    np.testing.assert_allclose(f.truth_position_ned_m, traj.position(f.stamp_ns * 1e-9 - VIDEO_START_S), atol=0.01)


def test_a_recording_gets_mocap_truth_from_a_csv_on_another_clock(inputs, tmp_path, capsys):
    d, traj = inputs
    rec = tmp_path / "rec.mcap"
    assert main(["import", str(d / "flight.avi"), "--camera", str(d / "camera.toml"), "--log", str(d / "flight.bin"),
                 "--offset", str(VIDEO_START_S), "--out", str(rec)]) == 0
    mocap_start = 4.2   # the flight's t = 0 at 4.2 s of the mocap clock: truth offset = 4.2 - 17.35
    write_pose_csv(tmp_path / "poses.csv", traj, mocap_start, 20.0)
    capsys.readouterr()
    ds = tmp_path / "with-mocap.mcap"
    assert main(["import", str(rec), "--truth", str(tmp_path / "poses.csv"), "--world-frame", "zup_xnorth",
                 "--out", str(ds)]) == 0
    text = capsys.readouterr().out
    offset, corr = _offset(text, "truth")
    assert abs(offset - (mocap_start - VIDEO_START_S)) < 0.005 and corr > 0.95
    m = re.search(r"differ by ([0-9.]+) deg", text)
    assert m, text
    tilt = float(m.group(1))
    assert tilt < 0.5   # the autopilot's 2 mrad attitude error
    f = load_flight(ds).frames[50]
    np.testing.assert_allclose(f.truth_position_ned_m, traj.position(f.stamp_ns * 1e-9 - VIDEO_START_S), atol=2e-3)


def test_a_recording_with_the_mocap_node_takes_its_truth_on_the_stack_clock(inputs, tmp_path, capsys):
    """The mocap node's estimates (services/mocap/core.py: its real core, fed the flight's
    poses at 100 Hz on the stack clock, 5 ms latency) recorded beside the frames."""
    d, traj = inputs
    rec = tmp_path / "rec.mcap"
    assert main(["import", str(d / "flight.avi"), "--camera", str(d / "camera.toml"), "--log", str(d / "flight.bin"),
                 "--offset", str(VIDEO_START_S), "--out", str(rec)]) == 0
    core = MocapEstimator(MocapConfig(world_frame="ned", latency_s=0.005))
    with DatasetWriter(tmp_path / "mocap.mcap") as w:
        for k in range(int(VIDEO_S * 100) + 200):
            t_rx = VIDEO_START_S - 1.0 + k / 100 + 0.005   # received 5 ms after the pose's instant
            est = core.update(traj.position(t_rx - 0.005 - VIDEO_START_S), int(round(t_rx * 1e9)))
            if est is not None:
                w.write("vo/estimate", est)
    capsys.readouterr()
    ds = tmp_path / "with-mocap.mcap"
    assert main(["import", str(rec), "--truth", str(tmp_path / "mocap.mcap"), "--out", str(ds)]) == 0
    assert "no attitude, taken as on the data set's clock (offset 0)" in capsys.readouterr().out
    for f in load_flight(ds).frames[5::30]:
        t = f.stamp_ns * 1e-9 - VIDEO_START_S
        np.testing.assert_allclose(f.truth_position_ned_m, traj.position(t), atol=1e-3)
        np.testing.assert_allclose(f.truth_velocity_ned_mps, traj.velocity(t), atol=0.1)  # the node's low pass


def test_a_hover_and_another_flight_are_refused_not_guessed(inputs, tmp_path, capsys):
    d, traj = inputs
    other = flight(seed=8)
    write_dataflash(tmp_path / "other.bin", other, VIDEO_START_S, LOG_S)
    out = tmp_path / "ds.mcap"
    assert main(["import", str(d / "flight.avi"), "--camera", str(d / "camera.toml"), "--log",
                 str(tmp_path / "other.bin"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "give the offset by hand" in err and not out.exists()
    # the true offset (17.35 s) outside the window searched: refused, not the best wrong one
    assert main(["import", str(d / "flight.avi"), "--camera", str(d / "camera.toml"), "--log",
                 str(d / "flight.bin"), "--search", "5", "--out", str(out)]) == 2
    assert "the peak is below" in capsys.readouterr().err and not out.exists()
    hover = _Hover()
    write_video(tmp_path / "hover.avi", hover, 3.0)
    write_dataflash(tmp_path / "hover.bin", hover, VIDEO_START_S, LOG_S)
    assert main(["import", str(tmp_path / "hover.avi"), "--camera", str(d / "camera.toml"), "--log",
                 str(tmp_path / "hover.bin"), "--out", str(out)]) == 2
    assert "no common motion" in capsys.readouterr().err and not out.exists()


class _Hover:
    """A still hover at 1 m (the camera sees the same mat; only noise moves)."""

    def position(self, t: float) -> np.ndarray:
        return np.array([0.3, 0.2, -1.0])

    def velocity(self, t: float) -> np.ndarray:
        return np.zeros(3)

    def rotation(self, t: float) -> Rotation:
        return Rotation.identity()
