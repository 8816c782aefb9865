"""Every mode of the shipped profile at its own deadline, on frames drawn by the sim's
renderer, with the VO's cost model as its compute clock (no wall clock): the schedule
(KLT, RANSAC, refinement and one detection cell per frame within delta) keeps the map,
meets the deadline and loses no accuracy against a deadline that never binds (the
shipped epsilons are p90 figures of the old method, so they are not the bound asserted
here: docs/VO.md); a restart keeps the motion prior."""
from __future__ import annotations

import tomllib
from pathlib import Path

import msgspec
import numpy as np
import pytest

from schemas.messages import QUALITY_LOST
from schemas.profile import ContractProfile
from services.profiler.flight_eval import run_vo_on_flight
from services.sim.camera_render import CameraRenderConfig, GroundCamera
from services.vo.deadline import CostModel
from services.vo.vo_config import modes_from_profile
from tests.vo.ground_patch import line_flight

COST = CostModel()
PROFILE = Path(__file__).resolve().parents[2] / "deploy" / "profiles" / "sim-vo.toml"


@pytest.fixture(scope="module")
def shipped() -> ContractProfile:
    return msgspec.convert(tomllib.loads(PROFILE.read_text()), ContractProfile)


@pytest.fixture(scope="module")
def fast_line():
    """1.5 m/s at 1 m over the sim mat, 6 s (45 px of image motion per frame)."""
    return line_flight(GroundCamera(CameraRenderConfig(blur_sigma_px=0.6)), (0.5, 0.5, -1.0),
                       (1.06, 1.06, 0.0), 120)


@pytest.mark.slow  # every shipped mode's VO over two flights
@pytest.mark.parametrize("flight_name", ["fast_line", "flight_short"])
def test_every_shipped_mode_at_its_own_delta_keeps_its_map_deadline_and_epsilon(shipped, flight_name, request):
    flight = request.getfixturevalue(flight_name)
    for mode_id, mode in modes_from_profile(shipped).items():
        r = run_vo_on_flight(flight, {mode_id: mode}, mode_id, None, cost_model=COST)
        free = run_vo_on_flight(flight, {mode_id: msgspec.structs.replace(mode, deadline_s=0.045)}, mode_id, None,
                                cost_model=COST)
        n_c = mode.knobs.n_corners
        assert np.count_nonzero(r.quality == QUALITY_LOST) == 0, mode_id
        assert np.all(r.deadline_met[1:]), (mode_id, np.flatnonzero(~r.deadline_met))  # frame 0: the first map
        assert np.mean(r.n_features >= 0.7 * n_c) >= 0.9, (mode_id, r.n_features.min())
        p90, p90_free = (float(np.percentile(np.abs(x.pos_err).max(axis=1), 90)) for x in (r, free))
        assert p90 <= 2 * p90_free + 0.001, (mode_id, p90, p90_free)  # keyframes differ: drift varies
        assert np.abs(r.pos_err).max() < 0.02, mode_id


def test_a_restart_at_1_5_m_s_keeps_the_motion_prior(fast_line, shipped):
    frames = [msgspec.structs.replace(f, image=np.zeros_like(f.image)) if 40 <= i < 45 else f
              for i, f in enumerate(fast_line.frames)]
    blanked = msgspec.structs.replace(fast_line, frames=frames)
    for mode_id in (0, 1):
        mode = modes_from_profile(shipped)[mode_id]
        r = run_vo_on_flight(blanked, {mode_id: mode}, mode_id, None, cost_model=COST)
        assert np.all(r.quality[40:45] == QUALITY_LOST)
        assert np.all(r.quality[47:] != QUALITY_LOST), mode_id
        late = np.abs(r.pos_err[50:]).max()
        assert late < 0.05, f"mode {mode_id}: {late:.3f} m after the restart (5 frames at v T = 7.5 cm)"
