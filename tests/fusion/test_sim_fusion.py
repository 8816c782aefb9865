"""Issue 5's must-show behaviour, against the real sim physics and sensors (services/sim).

One 24 s flight of the simulator (take-off, then a 1 m circle at ~1 m/s) is recorded
once; VO estimates come from the project's truth-injected estimator
(services/vo/injected.py) driven by the sim's GroundTruth at each frame instant: the truth
with the contract mode's profiled, truncated error, released the mode's delta after the
frame (the contract mode cycles through the profile's four modes, one per frame). The
delay test uses a copy of the profile whose every mode has delta = 40 ms.
"""
import msgspec
import numpy as np
import pytest
from scipy.stats import chi2

from schemas.messages import QUALITY_OK
from schemas.profile import load_profile
from services.fusion.core import FusionCore
from services.vo.injected import InjectedEstimator
from tests.fusion.sim_flight import feed, fly, injected_arrivals, sim_tuned_config

PROFILE = load_profile("deploy/profiles/paper-odroid-svo.toml")
MODES = [m.id for m in PROFILE.modes]
DELAY_NS = 40_000_000
SETTLE_NS = 3_000_000_000


@pytest.fixture(scope="module")
def flight():
    return fly(24.0, seed=0, frame_period_ns=int(round(PROFILE.frame_period_s * 1e9)))


def _inject(flight, profile):
    est = InjectedEstimator(profile, np.random.default_rng(100), initial_mode=MODES[0])
    arrivals = injected_arrivals(flight, est, MODES)
    assert est.dropped == 0 and len(arrivals) == len(flight.frame_truths)
    return arrivals


@pytest.fixture(scope="module")
def arrivals(flight):
    """[(arrival, estimate)]: each released its mode's delta after its frame."""
    return _inject(flight, PROFILE)


@pytest.fixture(scope="module")
def arrivals_40ms(flight):
    """The same errors (same seed), every mode's delta = 40 ms."""
    late = msgspec.structs.replace(PROFILE, modes=[msgspec.structs.replace(m, delta_s=DELAY_NS * 1e-9)
                                                   for m in PROFILE.modes])
    return _inject(flight, late)


def _restamped(arrivals):
    """Each estimate stamped with its arrival time (fusing it as if undelayed)."""
    return [(a, msgspec.structs.replace(m, stamp_ns=a)) for a, m in arrivals]


def _settled(flight, items, key):
    t0 = int(flight.truth_t_ns[0]) + SETTLE_NS
    return [x for x in items if key(x) > t0]


def _p90(errors) -> float:
    return float(np.percentile(np.linalg.norm(np.asarray(errors), axis=1), 90))


def test_fused_error_is_below_the_injected_error_and_velocity_nees_is_consistent(flight, arrivals):
    run = feed(FusionCore(sim_tuned_config(), PROFILE), flight, arrivals)
    frames = _settled(flight, run.frames, lambda f: f.stamp_ns)
    assert len(frames) > 350
    fused = [np.subtract(f.position_ned_m, flight.truth_at(f.stamp_ns)[0]) for f in frames]
    injected = [np.subtract(m.position_ned_m, flight.truth_at(m.stamp_ns)[0])
                for m in _settled(flight, [m for _, m in arrivals], lambda m: m.stamp_ns)]
    lo, hi = chi2.ppf([0.025, 0.975], 3)
    nees = []
    for f in frames:
        e = np.subtract(f.velocity_ned_mps, flight.truth_at(f.stamp_ns)[1])
        p_vv = np.asarray(f.covariance).reshape(6, 6)[3:, 3:]
        nees.append(float(e @ np.linalg.solve(p_vv, e)))
    inside = float(np.mean((np.array(nees) > lo) & (np.array(nees) < hi)))
    print(f"fused p90 {_p90(fused):.4f} m, injected p90 {_p90(injected):.4f} m, "
          f"velocity NEES inside [{lo:.3f}, {hi:.3f}] on {inside:.3f} of {len(nees)} frames, "
          f"mean NEES {np.mean(nees):.2f}")
    assert _p90(fused) < _p90(injected)
    assert inside >= 0.90
    assert all(f.quality == QUALITY_OK for f in frames)


def test_delay_compensation_beats_fusing_40ms_late_estimates_as_undelayed(flight, arrivals_40ms):
    assert all(a - m.stamp_ns == DELAY_NS for a, m in arrivals_40ms)
    errors = {}
    for name, arr in (("compensated", arrivals_40ms), ("naive", _restamped(arrivals_40ms))):
        run = feed(FusionCore(sim_tuned_config(), PROFILE), flight, arr)
        ticks = _settled(flight, run.ticks, lambda t: t[0])
        errors[name] = _p90([np.subtract(est.position_ned_m, flight.truth_at(t)[0]) for t, est, _ in ticks])
    print(f"current-state position error p90: compensated {errors['compensated']:.4f} m, "
          f"naive {errors['naive']:.4f} m")
    assert errors["compensated"] < 0.8 * errors["naive"]


def test_one_second_vo_outage_stays_bounded_and_raises_the_gap_flag(flight, arrivals):
    t_out = int(flight.truth_t_ns[0]) + 12_000_000_000
    kept = [(a, m) for a, m in arrivals if not t_out <= m.stamp_ns < t_out + 1_000_000_000]
    assert len(arrivals) - len(kept) == 20
    run = feed(FusionCore(sim_tuned_config(), PROFILE), flight, kept)
    window = [tick for tick in run.ticks if t_out + 300_000_000 <= tick[0] < t_out + 1_000_000_000]
    gap = [(t, est, flags) for t, est, flags in window if est is not None]
    assert len(gap) == len(window), "a current estimate at every control tick of the outage"
    err = [np.subtract(est.position_ned_m, flight.truth_at(t)[0]) for t, est, _ in gap]
    sd = [np.sqrt(np.trace(np.asarray(est.covariance).reshape(6, 6)[:3, :3])) for _, est, _ in gap]
    print(f"1 s outage: position error p90 {_p90(err):.4f} m, position std {sd[0]:.4f} -> {sd[-1]:.4f} m")
    assert _p90(err) < 0.15
    assert sd[-1] > sd[0]
    assert all("vo_gap" in flags and est.quality != QUALITY_OK for _, est, flags in gap)
    after = [flags for t, _, flags in run.ticks if t > t_out + 1_500_000_000]
    assert after and all("vo_gap" not in flags for flags in after)


def test_shuffled_and_duplicated_estimates_do_not_change_the_result(flight, arrivals):
    ref_core = FusionCore(sim_tuned_config(), PROFILE)
    ref = feed(ref_core, flight, arrivals)
    rng = np.random.default_rng(9)
    shuffled = [(a + int(rng.integers(0, 150_000_000)), m) for a, m in arrivals]
    dups = [shuffled[i] for i in rng.choice(len(shuffled), len(shuffled) // 4, replace=False)]
    shuffled = sorted(shuffled + [(a + 20_000_000, m) for a, m in dups], key=lambda a: a[0])
    assert any(b[1].stamp_ns < a[1].stamp_ns for a, b in zip(shuffled, shuffled[1:], strict=False))
    core = FusionCore(sim_tuned_config(), PROFILE)
    run = feed(core, flight, shuffled)
    t_end = int(flight.truth_t_ns[-1])
    counts = core.status(t_end).counts
    assert counts["duplicate"] == len(dups) and counts["rolled_back"] > 100
    assert sorted(f.frame_seq for f in run.frames) == sorted(f.frame_seq for f in ref.frames)
    a, b = ref_core.current(t_end), core.current(t_end)
    assert a is not None and b is not None
    np.testing.assert_allclose(b.position_ned_m, a.position_ned_m, atol=1e-9)
    np.testing.assert_allclose(b.velocity_ned_mps, a.velocity_ned_mps, atol=1e-9)
    np.testing.assert_allclose(b.covariance, a.covariance, atol=1e-12)

    def p90(frames):
        return _p90([np.subtract(f.position_ned_m, flight.truth_at(f.stamp_ns)[0])
                     for f in _settled(flight, frames, lambda f: f.stamp_ns)])
    print(f"frame error p90 in order {p90(ref.frames):.4f} m, shuffled+duplicated {p90(run.frames):.4f} m")
    assert p90(run.frames) < 1.25 * p90(ref.frames)
