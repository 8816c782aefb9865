"""`contractflight experiment` on the lockstep stack, as a small grid (one trajectory flown
twice as fast, one seed, the fixed-mode baseline and RAMPC): it flies each setting, writes
REPORT.md with the J_true table and scores.json with every flight's score, and the scores
are those of the same flights flown directly (the CLI adds no wiring of its own)."""
from __future__ import annotations

import msgspec
import pytest

from services.experiment.cli import main
from services.experiment.config import FlightConfig, Setting
from services.experiment.flight import fly
from services.experiment.metrics import FlightScore, without_wall_clock


@pytest.mark.slow  # a grid of lockstep flights, each flown twice
def test_a_small_grid_flies_every_setting_and_writes_the_report(tmp_path):
    out = tmp_path / "exp"
    rc = main(["--trajectory", "deploy/trajectories/hourglass.toml", "--seeds", "1", "--alphas", "0.01",
               "--controllers", "fixed_rmpc", "rampc", "--modes", "3", "--time-scale", "2", "--out", str(out)])
    assert rc == 0
    scores = msgspec.json.decode((out / "scores.json").read_bytes(), type=list[FlightScore])
    assert [s.label for s in scores] == ["fixed_rmpc mode 3", "rampc alpha=0.01"]
    assert all(s.estimator == "injected" and s.steps == 150 and s.failsafe == "" for s in scores)
    report = (out / "REPORT.md").read_text()
    assert "rampc alpha=0.01" in report and "fixed_rmpc mode 3" in report
    assert (out / "performance-hourglass.png").stat().st_size > 0
    direct, _ = fly(Setting(controller="rampc", alpha=0.01), FlightConfig(time_scale=2.0))
    assert msgspec.json.encode(without_wall_clock(direct)) == msgspec.json.encode(without_wall_clock(scores[1]))
