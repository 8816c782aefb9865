"""docs/VO.md's table: every shipped mode at its own delta (the VO's cost model as its
compute clock) over level line flights at 1 m drawn by the sim's renderer on four grounds
(the sim mat; scikit-image's grass, gravel and brick photographs tiled at 2.5 mm/texel),
at 0.5, 1.0 and 1.5 m/s: p95 (the profile's quantile) of |error|_inf and the share of LOST frames, against the
profile's epsilon. Run: .venv/bin/python -m tests.vo.ground_table (needs scikit-image)."""
from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import msgspec
import numpy as np

from schemas.messages import QUALITY_LOST
from schemas.profile import ContractProfile
from services.profiler.flight_eval import run_vo_on_flight
from services.sim.camera_render import CameraRenderConfig, GroundCamera
from services.vo.deadline import CostModel
from services.vo.vo_config import modes_from_profile
from tests.vo.ground_patch import camera_with_ground, line_flight

PROFILE = Path(__file__).resolve().parents[2] / "deploy/profiles/sim-vo.toml"
SPEEDS_MPS = (0.5, 1.0, 1.5)
N_FRAMES = 60


def _cameras() -> dict[str, GroundCamera]:
    import skimage.data

    cams = {"sim mat": GroundCamera(CameraRenderConfig(blur_sigma_px=0.6))}
    for name in ("grass", "gravel", "brick"):
        ground = getattr(skimage.data, name)()
        cams[name] = camera_with_ground(GroundCamera(CameraRenderConfig(blur_sigma_px=0.6)), ground)
    return cams


def main() -> int:
    profile = msgspec.convert(tomllib.loads(PROFILE.read_text()), ContractProfile)
    modes = modes_from_profile(profile)
    eps = {m.id: m.epsilon_m for m in profile.modes}
    cams = _cameras()
    columns = " | ".join(f"{g} {v}" for g in cams for v in SPEEDS_MPS)
    print("| mode (#C) | delta ms | profile eps cm | " + columns + " |")
    print("|" + "---|" * (3 + len(cams) * len(SPEEDS_MPS)))
    flights = {(g, v): line_flight(cam, (0.6, 0.6, -1.0), (v / 2 ** 0.5, v / 2 ** 0.5, 0.0), N_FRAMES, seed=1)
               for g, cam in cams.items() for v in SPEEDS_MPS}
    for mode_id, mode in modes.items():
        cells = []
        for flight in flights.values():
            r = run_vo_on_flight(flight, {mode_id: mode}, mode_id, None, cost_model=CostModel())
            p95 = float(np.percentile(np.abs(r.pos_err).max(axis=1), 95))  # the profile's quantile
            lost = np.mean(r.quality == QUALITY_LOST)
            cells.append(f"{p95 * 100:.2f}" + (f" ({lost:.0%} lost)" if lost else ""))
        print(f"| {mode_id} ({mode.knobs.n_corners}) | {mode.deadline_s * 1e3:.2f} | {eps[mode_id] * 100:.2f} | "
              + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
