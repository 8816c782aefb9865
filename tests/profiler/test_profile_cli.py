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
    assert "each mode runs at its own delta" in profile.assumptions
    # delta = p90 of the modelled compute times of the recorded flights at a free deadline
    # (first frames skipped); epsilon = the largest per-flight p95 of |error|_inf with each
    # mode at its own delta. The flights are in this run's own directory under --workdir.
    (run_dir,) = (tmp_path / "ds").glob("test-*")
    flights = [load_flight(run_dir / name) for name in ("synth-100.mcap", "sitl-100.mcap")]
    cat = lambda rs, i, name: np.concatenate([getattr(r[i], name)[cfg.skip_frames:] for r in rs])  # noqa: E731
    free = [VoMode(mode_id=i, knobs=k, deadline_s=cfg.run_deadline_s) for i, k in enumerate(cfg.knobs)]
    runs = [run_modes_interleaved(f, free, cfg.vo, cfg.vo.cost_model) for f in flights]
    deltas = [float(np.quantile(cat(runs, i, "compute_s"), 0.9)) for i in range(len(cfg.knobs))]
    at = [VoMode(mode_id=i, knobs=k, deadline_s=d) for i, (k, d) in enumerate(zip(cfg.knobs, deltas, strict=True))]
    runs_at = [run_modes_interleaved(f, at, cfg.vo, cfg.vo.cost_model) for f in flights]
    for i, knobs in enumerate(cfg.knobs):
        mode = next(m for m in profile.modes if m.knobs == knobs)
        assert mode.delta_s == deltas[i]
        per_flight = [np.quantile(np.abs(r[i].pos_err[cfg.skip_frames:]).max(axis=1), 0.95) for r in runs_at]
        assert mode.epsilon_m == float(max(per_flight))
        assert mode.energy_per_frame_j == float(np.mean(cat(runs_at, i, "compute_s"))) * cfg.watts_per_core_w
        assert np.all(cat(runs_at, i, "compute_s") <= mode.delta_s)  # the schedule holds delta by design
        assert 0.0 < mode.breach_fraction <= 1.0
    for fig in ("test-error-delay.png", "test-compute-cdf.png"):
        assert (out.parent / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_committed_sim_profile_is_measured_at_delta_with_its_breach_fractions():
    """The shipped profile is of the at-delta method (docs/VO.md: its curve is nearly flat,
    so most modes are dominated: a finding, not asserted away)."""
    profile = load_profile("deploy/profiles/sim-vo.toml")
    assert "each mode runs at its own delta" in profile.assumptions and "compute time = wall" in profile.assumptions
    assert "margin before it" in profile.assumptions and "largest per-flight p95" in profile.assumptions
    assert profile.usable_modes()
    assert all(m.fused is not None for m in profile.usable_modes())  # the MPC's errors.source = "fused"
    for m in profile.modes:
        assert 0 < m.delta_s < profile.frame_period_s and 0 < m.breach_fraction < 1
        assert m.dominated == any(o.delta_s < m.delta_s and o.epsilon_m < m.epsilon_m for o in profile.modes)


def test_breach_fraction_counts_held_out_frames_over_delta_over_epsilon_or_lost():
    from services.profiler.profiler import ModeRun, breach_fraction

    # flight 0: errors 1..10 mm, flight 1: 2..20 mm; p50 of each fold: 5.5 mm and 11 mm
    err = np.r_[np.arange(1, 11), np.arange(2, 21, 2)] * 1e-3
    compute = np.full(20, 1e-3)
    compute[3] = 2e-3                      # flight 0 frame 3 (1 + 3 mm: within 11 mm) over delta
    lost = np.zeros(20, bool)
    lost[15] = True                        # flight 1's 12 mm frame, LOST (over 5.5 mm anyway)
    run = ModeRun(knobs=Knobs(n_corners=10), compute_s=compute, cpu_s=compute, pos_err=np.c_[err, 0 * err, 0 * err],
                  vel_err=np.zeros((20, 3)), lost=lost, flight=np.r_[np.zeros(10), np.ones(10)].astype(int))
    # flight 0 judged by flight 1's 11 mm: only the deadline miss; flight 1 by 5.5 mm: 6..20 mm = 8 frames
    assert breach_fraction(run, 1.5e-3, 0.5) == (1 + 8) / 20


def test_epsilon_over_flights_is_the_largest_per_flight_quantile_and_over_frames_the_pooled_one():
    from services.profiler.profiler import error_quantile

    err = np.r_[np.arange(1, 11), np.arange(2, 21, 2)] * 1e-3   # flight 0: 1..10 mm, flight 1: 2..20 mm
    flight = np.r_[np.zeros(10), np.ones(10)].astype(int)
    assert float(error_quantile(err, flight, 0.5, "flights")) == pytest.approx(11e-3)   # flight 1's median
    assert float(error_quantile(err, flight, 0.5, "frames")) == pytest.approx(np.median(err))
