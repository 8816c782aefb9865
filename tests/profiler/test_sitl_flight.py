"""A closed-loop SITL flight (lockstep sim + MPC on the truth-injected estimator, camera
rendering) recorded as a data set the profiler reads: frames at k T, truth at the frame
instants and consistent with the images (the VO run on them tracks the truth), and the
motion of a flying vehicle (tilt), not a kinematic pose sequence."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from schemas.messages import CameraFrame, GroundTruth
from services.profiler.dataset import read_records
from services.profiler.flight_eval import run_modes_interleaved
from services.profiler.flight_replay import load_flight
from services.profiler.profiler import default_knob_grid
from services.profiler.sitl_flight import SitlFlightConfig, record_sitl_flight
from services.vo.deadline import CostModel
from services.vo.vo_config import VoMode

PERIOD_NS = 50_000_000
pytestmark = pytest.mark.slow  # a closed-loop lockstep flight is recorded first


@pytest.fixture(scope="module")
def sitl_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("sitl") / "sitl-3.mcap"
    n = record_sitl_flight(path, SitlFlightConfig(duration_s=6.0), seed=3)
    assert n > 100
    return path


def test_sitl_recording_stamps_frames_at_k_t_with_truth_at_the_same_instant(sitl_path):
    recs = list(read_records(sitl_path))
    frames = [m for _, m in recs if isinstance(m, CameraFrame)]
    truth = {m.stamp_ns: m for _, m in recs if isinstance(m, GroundTruth)}
    stamps = np.array([f.stamp_ns for f in frames])
    assert np.all(stamps % PERIOD_NS == 0)
    assert np.all(np.diff(stamps) == PERIOD_NS)
    assert set(stamps) == set(truth)
    assert -truth[stamps[0]].position_ned_m[2] >= 0.6  # recording starts in the air


def test_sitl_recording_loads_in_the_profiler_and_the_vo_tracks_its_truth(sitl_path):
    flight = load_flight(sitl_path)
    assert len(flight.frames) > 100 and flight.camera.width > 0
    assert all(np.isfinite(f.range_m) for f in flight.frames)
    knobs = default_knob_grid()[-2]
    [res] = run_modes_interleaved(flight, [VoMode(mode_id=0, knobs=knobs, deadline_s=0.045)], cost_model=CostModel())
    p90 = np.nanpercentile(np.abs(res.pos_err[3:]), 90, axis=0)
    assert np.all(p90 < 0.03), p90
    # the truth belongs to the frame's instant: against the next frame's truth the error grows
    truth = np.array([f.truth_position_ned_m for f in flight.frames])
    est = truth + res.pos_err
    shifted = np.nanmean(np.linalg.norm(est[3:-1] - truth[4:], axis=1))
    assert np.nanmean(np.linalg.norm(res.pos_err[3:-1], axis=1)) < 0.5 * shifted


def test_sitl_recording_has_the_tilt_of_a_flying_vehicle(sitl_path):
    q = np.array([f.q_wxyz for f in load_flight(sitl_path).frames])
    tilt = np.degrees(Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_euler("ZYX")[:, 1:])
    assert np.abs(tilt).max() > 2.0 and tilt.std(axis=0).min() > 0.3
