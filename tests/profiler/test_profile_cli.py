"""`contractflight profile` writes a valid profile and the two figures from synthetic and
closed-loop SITL flights; the committed sim profile meets the issue's shape (>= 4
non-dominated modes, delta spanning >= 2x). The CLI run here takes compute time from the
VO's cost model (compute_clock = "model"), so its deltas are exact figures, not a
measurement of this machine's load; the measured profile is `make profile`'s job."""
from __future__ import annotations

import numpy as np
import pytest

from schemas.profile import Knobs, load_profile
from services.profiler.flight_eval import run_modes_interleaved
from services.profiler.flight_replay import load_flight
from services.profiler.profile_cli import main
from services.profiler.profiler import ProfilerConfig
from services.vo.vo_config import VoMode


@pytest.mark.slow
def test_profile_cli_on_a_sim_data_set_writes_a_loadable_profile_and_plots(tmp_path):
    import msgspec
    import tomli_w

    cfg = ProfilerConfig(knobs=[Knobs(n_corners=20), Knobs(n_corners=80), Knobs(n_corners=200)],
                         compute_clock="model")
    (tmp_path / "p.toml").write_text(tomli_w.dumps(msgspec.to_builtins(cfg)))
    out = tmp_path / "prof" / "test.toml"
    rc = main(["--synthetic", "1", "--duration", "3", "--sitl", "1", "--sitl-duration", "2",
               "--workdir", str(tmp_path / "ds"),
               "--config", str(tmp_path / "p.toml"), "--name", "test", "--out", str(out)])
    assert rc == 0
    profile = load_profile(out)
    assert [m.knobs.n_corners for m in sorted(profile.modes, key=lambda m: m.knobs.n_corners)] == [20, 80, 200]
    assert profile.measurement.power_source == "cpu_time_x_watts"
    dataset = profile.measurement.dataset
    assert "synth: synth-100.mcap" in dataset and "sitl: sitl-100.mcap" in dataset
    assert all(0 < m.delta_s < profile.frame_period_s and m.epsilon_m > 0 and m.energy_per_frame_j > 0
               for m in profile.modes)
    assert "cost model" in profile.assumptions
    # delta = p90 of the modelled compute times of the recorded flights (first frames skipped)
    flights = [load_flight(tmp_path / "ds" / name) for name in ("synth-100.mcap", "sitl-100.mcap")]
    modes = [VoMode(mode_id=i, knobs=k, deadline_s=cfg.run_deadline_s) for i, k in enumerate(cfg.knobs)]
    runs = [run_modes_interleaved(f, modes, cfg.vo, cfg.vo.cost_model) for f in flights]
    for i, knobs in enumerate(cfg.knobs):
        compute = np.concatenate([r[i].compute_s[cfg.skip_frames:] for r in runs])
        mode = next(m for m in profile.modes if m.knobs == knobs)
        assert mode.delta_s == float(np.percentile(compute, 90))
        assert mode.energy_per_frame_j == float(np.mean(compute)) * cfg.watts_per_core_w
    for fig in ("test-error-delay.png", "test-compute-cdf.png"):
        assert (out.parent / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_committed_sim_profile_has_four_non_dominated_modes_spanning_2x():
    profile = load_profile("deploy/profiles/sim-vo.toml")
    usable = profile.usable_modes()
    assert len(usable) >= 4
    deltas = [m.delta_s for m in usable]
    assert max(deltas) >= 2 * min(deltas)
    for m in profile.modes:
        assert m.dominated == any(o.delta_s < m.delta_s and o.epsilon_m < m.epsilon_m for o in profile.modes)
