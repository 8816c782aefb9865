"""Tightened sets of eq. (13), invariant/terminal sets of eq. (16)-(17), emptiness refusal."""
from __future__ import annotations

import msgspec
import numpy as np
import pytest

from services.mpc.cli import main as mpc_main
from services.mpc.gains import closed_loop
from services.mpc.invariant import EmptySetError
from services.mpc.modesets import build_design, hover_point
from services.mpc.sets import error_box, w_hat


def test_tightened_sets_shrink_monotonically(robust):
    """Z_{j+1}(eps_k, eps) is a subset of Z_j(eps, eps) (eq. 13b) for every mode pair."""
    for (_, j), ps in robust.pairs.items():
        same = robust.pairs[(j, j)]
        assert np.all(ps.lo[1:] >= same.lo[:-1] - 1e-12)
        assert np.all(ps.hi[1:] <= same.hi[:-1] + 1e-12)
        assert np.all(ps.hi > ps.lo)


def test_tightening_matches_brute_force_sampled_disturbances(robust, profile, config):
    """The margin of Z_N equals eps + the worst case of sum_l L_l F w_hat_l: random vertex
    samples never exceed it and the sign-aligned vertex sequence attains it."""
    rng = np.random.default_rng(1)
    n, j = robust.horizon, 3
    mode = profile.usable_modes()[j]
    md = robust.modes[j]
    for axis in range(3):
        am = md.axes[axis]
        phi = closed_loop(am, md.gains[axis])
        w = w_hat(config, am, mode, mode, axis, robust.period_s)
        total = np.zeros((4000, 3))
        for step in range(n):
            samples = w.sample(rng, 4000, vertices=True)
            total += samples @ (np.linalg.matrix_power(phi, step) @ am.f_hat).T
        e = error_box(config.errors, mode, axis)[0]
        total[:, :2] += rng.choice([-1, 1], size=(4000, 2)) * e
        m_n = (robust.pairs[(j, j)].hi[0, axis] + np.r_[e, 0]) - robust.pairs[(j, j)].hi[n, axis]
        assert np.all(np.abs(total).max(axis=0) <= m_n + 1e-9)
        for comp in range(3):  # the aligned vertex sequence attains the margin exactly
            c = np.eye(3)[comp]
            reach = sum(np.abs(c @ np.linalg.matrix_power(phi, step) @ am.f_hat @ g.m) @ g.r
                        for step in range(n) for g in w.gens)
            assert reach + (e[comp] if comp < 2 else 0.0) == pytest.approx(m_n[comp], rel=1e-9)


def test_invariant_set_is_robustly_invariant_under_sampled_disturbances(invariant, profile, config):
    """Z_f's C around the hover point (terminal = "invariant"; the tracking set's own test is
    tests/mpc/test_tracking_set.py)."""
    robust = invariant
    rng = np.random.default_rng(2)
    j = 0
    md, mode = robust.modes[j], profile.usable_modes()[j]
    for axis in range(3):
        am, c_set = md.axes[axis], md.invariant[axis]
        phi = closed_loop(am, md.gains[axis])
        l_n = np.linalg.matrix_power(phi, robust.horizon)
        zc = hover_point(config, axis)
        lo, hi = c_set.bounding_box()
        pts = rng.uniform(lo, hi, size=(20000, 3))
        inside = pts[np.all(pts @ c_set.H.T <= c_set.h, axis=1)]
        assert len(inside) > 100
        w = w_hat(config, am, mode, mode, axis, robust.period_s)
        d = w.sample(rng, len(inside), vertices=True) @ (l_n @ am.f_hat).T
        nxt = (inside - zc) @ phi.T + zc + d
        assert np.all(nxt @ c_set.H.T <= c_set.h + 1e-9)


@pytest.mark.slow  # the robust sets of a second error model
def test_report_error_model_with_paper_velocity_bounds_is_refused(profile, estimator_config):
    """The report's independent model on the estimator's own contracts (velocity bound 8 eps)."""
    cfg = msgspec.structs.replace(estimator_config, cache_dir="",
                                  errors=msgspec.structs.replace(estimator_config.errors, kind="independent"))
    with pytest.raises(EmptySetError, match="mode 0 .*input range.*empty"):
        build_design(profile, cfg, "robust")


@pytest.mark.slow  # `contractflight mpc sets` computes the sets in a fresh process
def test_cli_sets_prints_volumes_and_refuses_empty_sets(capsys, estimator_config, tmp_path):
    """On the estimator's own contracts, whose independent-model sets are empty."""
    import tomli_w
    cfg_path = tmp_path / "mpc.toml"
    cfg_path.write_text(tomli_w.dumps(msgspec.to_builtins(estimator_config)))
    assert mpc_main(["sets", "--profile", "deploy/profiles/paper-odroid-svo.toml",
                     "--config", str(cfg_path)]) == 0
    out = capsys.readouterr().out
    assert "volume Z_N (m^3)" in out and out.count("\n| ") >= 5
    assert mpc_main(["sets", "--profile", "deploy/profiles/paper-odroid-svo.toml",
                     "--config", str(cfg_path), "--error-model", "independent"]) == 2
    assert "refused" in capsys.readouterr().err


def test_the_fused_source_bounds_the_fused_error_and_its_measured_increments(profile, config):
    """errors.source = "fused": E and D are the mode's FusedContract per axis (deploy/mpc.toml's
    choice); "estimator": the mode's own eps and the configured fractions of it."""
    from services.mpc.sets import increment_set

    assert config.errors.source == "fused"
    mk, m = profile.usable_modes()[0], profile.usable_modes()[3]
    for axis in range(3):
        r, s = error_box(config.errors, m, axis)
        assert r == pytest.approx([m.fused.epsilon_m[axis], m.fused.epsilon_vel_mps[axis]])
        assert s == pytest.approx([m.fused.sigma_m[axis], m.fused.sigma_vel_mps[axis]])
        d = increment_set(config, mk, m, axis).gens[0].r
        incs = [[x.fused.increment_m[axis], x.fused.increment_vel_mps[axis]] for x in (mk, m)]
        drop = np.maximum(error_box(config.errors, mk, axis)[0] - r, 0.0)   # eps_k - eps, where positive
        assert d == pytest.approx(np.max(incs, axis=0) + drop)
    est = msgspec.structs.replace(config, errors=msgspec.structs.replace(config.errors, source="estimator"))
    r, _ = error_box(est.errors, m, 0)
    assert r == pytest.approx([m.epsilon_m, m.epsilon_vel_mps])
    f = np.array([est.errors.pos_increment_fraction, est.errors.vel_increment_fraction])
    assert increment_set(est, m, m, 0).gens[0].r == pytest.approx(f * r)


def test_the_fused_source_refuses_a_profile_without_fused_contracts(profile, config, tmp_path):
    bare = msgspec.structs.replace(profile, modes=[msgspec.structs.replace(x, fused=None) for x in profile.modes])
    cfg = msgspec.structs.replace(config, cache_dir=str(tmp_path))
    with pytest.raises(ValueError, match=r"mode 0 has no fused contract.*profile fused"):
        build_design(bare, cfg, "robust")
