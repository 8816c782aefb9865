"""`contractflight profile` on a user's data set: a missing stream is an error naming it
(not an IndexError deep in the replay), --out is never overwritten without --force."""
from __future__ import annotations

import numpy as np

from schemas.image import image_to_frame
from services.profiler.dataset import DatasetWriter
from services.profiler.dataset_check import summarize
from services.profiler.profile_cli import main
from services.sim.camera_render import GroundCamera


def _frames_only(path) -> None:
    """What `camera` + `record` alone give: frames and CameraInfo, nothing else."""
    camera, rng = GroundCamera(), np.random.default_rng(0)
    with DatasetWriter(path) as w:
        w.write("sim/camera_info", camera.camera_info())
        for k in range(3):
            img = camera.render(np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0, 0.0]), rng)
            w.write("sim/camera", image_to_frame(img, seq=k, stamp_ns=k * 50_000_000))


def test_a_data_set_of_frames_only_is_refused_naming_the_missing_streams(tmp_path, capsys):
    ds = tmp_path / "mine.mcap"
    _frames_only(ds)
    s = summarize(ds)
    assert s.counts["camera frames"] == 3 and s.counts["CameraInfo"] == 1
    assert [x.split(" (")[0] for x in s.missing] == ["attitude", "ground truth"]
    assert s.warnings and "range" in s.warnings[0]
    rc = main([str(ds), "--out", str(tmp_path / "p.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "no attitude" in err and "no ground truth" in err and "camera frames x3" in err
    assert not (tmp_path / "p.toml").exists()


def test_out_is_not_overwritten_without_force(tmp_path, capsys):
    out = tmp_path / "p.toml"
    out.write_text("kept")
    assert main(["--synthetic", "1", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == "kept"
