"""PX4 in the loop, the two records the autopilot tests use: the lockstep core's frame log
(PX4's time_usec and the wall instant each HIL_SENSOR frame was handed over: the truth of
the firmware clock) and extra parameter files booted as airframe defaults after ours."""
from __future__ import annotations

import csv
from pathlib import Path

import pytest

from services.sim.px4_airframe import airframe_script, param_lines
from services.sim.px4_lockstep import HilLockstep, Px4HilConfig
from services.sim.simulator import SimOptions, Simulator
from services.sim.vehicle import VehicleConfig


def test_the_frame_log_has_each_frames_px4_time_and_wall_instant(tmp_path: Path) -> None:
    wall = [100.0]
    path = tmp_path / "frames.csv"
    sim = Simulator(VehicleConfig(), SimOptions(motors="external", camera_enabled=False))
    core = HilLockstep(sim, Px4HilConfig(frame_log_path=str(path)), wall_s=lambda: wall[0])
    core.on_connect()
    for _ in range(3):
        wall[0] += 0.004
        assert core.on_idle(wall[0]) is not None
    core.on_disconnect()                                   # flushed
    rows = list(csv.DictReader(path.open()))
    assert [int(r["time_usec"]) for r in rows] == [4000, 8000, 12000, 16000]
    assert [int(r["sent_ns"]) for r in rows] == [int(round(t * 1e9)) for t in (100.0, 100.004, 100.008, 100.012)]
    assert {r["connection"] for r in rows} == {"1"}


def test_extra_parameter_files_become_defaults_after_ours(tmp_path: Path) -> None:
    f = tmp_path / "vision.params"
    f.write_text("# comment\nEKF2_EV_CTRL 7   # bits\n\nEKF2_HGT_REF 3\n")
    assert param_lines([f]) == ["param set-default EKF2_EV_CTRL 7", "param set-default EKF2_HGT_REF 3"]
    text = airframe_script(VehicleConfig(), [f])
    assert text.index("NAV_DLL_ACT") < text.index("EKF2_EV_CTRL 7") and text.endswith("EKF2_HGT_REF 3\n")
    f.write_text("EKF2_EV_CTRL\n")
    with pytest.raises(ValueError, match="NAME VALUE"):
        param_lines([f])


def test_the_shipped_vision_params_parse() -> None:
    lines = param_lines([Path(__file__).resolve().parents[2] / "deploy" / "autopilots" / "px4" / "vision.params"])
    assert "param set-default EKF2_EV_CTRL 7" in lines and "param set-default EKF2_GPS_CTRL 0" in lines
