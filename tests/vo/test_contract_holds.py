"""The shipped profile's contracts on flights it was not made from (issue 12): every mode
of deploy/profiles/sim-vo.toml at its own delta, on frames drawn by the project's
renderer over the sim mat and one photograph, meets its own epsilon and delta on >= 95 %
of the frames. Compute time is the VO's cost model (no wall clock here; the measured
compute time against delta is tests/bench/bench_vo.py's)."""
from __future__ import annotations

import numpy as np
import pytest

from schemas.messages import QUALITY_LOST
from schemas.profile import load_profile
from services.profiler.flight_eval import run_vo_on_flight
from services.profiler.flight_replay import Flight, load_flight
from services.profiler.synth_flight import SynthFlightConfig, record_synthetic_flight
from services.profiler.trajectory import TrajectoryConfig
from services.vo.deadline import CostModel
from services.vo.vo_config import modes_from_profile

PROFILE = "deploy/profiles/sim-vo.toml"
#: the profiler's skip_frames: the first map's frames are not part of a contract
SKIP = 3
#: held-out flights: seeds the shipped profile's flights (400-415) do not use
HELD_OUT = {"mat": (971, 1.0, 0.8), "grass": (972, 1.2, 0.6)}


@pytest.fixture(scope="module", params=sorted(HELD_OUT))
def held_out(request, tmp_path_factory) -> Flight:
    seed, height_m, amp_m = HELD_OUT[request.param]
    path = tmp_path_factory.mktemp("held-out") / f"{request.param}.mcap"
    config = SynthFlightConfig(duration_s=10.0, ground=request.param,
                               trajectory=TrajectoryConfig(altitude_m=height_m, horizontal_amp_m=amp_m))
    if request.param != "mat":
        pytest.importorskip("skimage", reason="the photographs are scikit-image's (the grounds extra)")
    record_synthetic_flight(path, config, seed=seed)
    return load_flight(path)


@pytest.mark.slow  # every shipped mode over two 10 s flights
def test_every_shipped_mode_meets_its_own_epsilon_and_delta_on_95_percent_of_held_out_frames(held_out):
    profile = load_profile(PROFILE)
    modes = modes_from_profile(profile)
    for m in profile.modes:
        r = run_vo_on_flight(held_out, {m.id: modes[m.id]}, m.id, None, cost_model=CostModel())
        err = np.abs(r.pos_err[SKIP:]).max(axis=1)
        within = (err <= m.epsilon_m) & (r.quality[SKIP:] != QUALITY_LOST)
        on_time = r.compute_s[SKIP:] <= m.delta_s
        assert np.mean(within & on_time) >= 0.95, (
            f"mode {m.id}: {np.mean(within):.1%} of frames within epsilon {m.epsilon_m * 100:.2f} cm "
            f"(p95 {np.quantile(err, 0.95) * 100:.2f} cm), {np.mean(on_time):.1%} within delta")
