"""The profiler's figures: the error-delay curve (the report's Fig. 9) and the CDF of
compute times per mode (its Fig. 17), as PNG files (matplotlib, Agg backend)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from schemas.profile import ContractProfile, Knobs  # noqa: E402
from services.profiler.profiler import ModeRun  # noqa: E402


def plot_error_delay(profile: ContractProfile, path: str | Path) -> Path:
    """epsilon and sigma_x/y/z versus delta, one point per mode, labelled with its id
    (knobs listed in the corner); the frame period is a line, or noted when off scale."""
    modes = profile.modes
    d = np.array([m.delta_s for m in modes]) * 1e3
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    ax.plot(d, [m.epsilon_m for m in modes], "o-", color="k",
            label="epsilon (|error|_inf quantile)")
    for axis, name in enumerate("xyz"):
        ax.plot(d, [m.sigma_m[axis] for m in modes], "s--", ms=4, label=f"sigma {name}")
    for i, (m, x) in enumerate(zip(modes, d, strict=True)):
        ax.annotate(f"{m.id}" + (" (dom.)" if m.dominated else ""), (x, m.epsilon_m),
                    textcoords="offset points", xytext=(-3, 8 if i % 2 == 0 else -14), fontsize=8)
    period_ms = profile.frame_period_s * 1e3
    x_max = max(d.max() * 1.3, 1.0)
    if period_ms <= x_max:
        ax.axvline(period_ms, color="r", lw=1, label="frame period")
    else:
        ax.plot([], [], " ", label=f"frame period T = {period_ms:.0f} ms (off scale, right)")
    ax.text(0.40, 0.70, "\n".join(f"mode {m.id}: {_knob_text(m.knobs)}" for m in modes), transform=ax.transAxes,
            va="top", ha="left", fontsize=6.5, family="monospace")
    ax.set_xlabel("delta: the mode's deadline, a compute-time quantile [ms]")
    ax.set_ylabel("position error [m]")
    ax.set_title(f"Error-delay curve ({profile.name})")
    ax.set_xlim(0, x_max)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def _knob_text(k: Knobs) -> str:
    """Knobs in one short line: #C, pyramid levels, KLT window/iterations, refinement."""
    return (f"#C={k.n_corners} L={k.pyramid_levels} W={k.klt_window_px} "
            f"I={k.klt_iterations} R={k.refine_iterations}")


def plot_compute_cdf(runs: list[ModeRun], path: str | Path) -> Path:
    """Empirical CDF of per-frame compute time for each knob setting."""
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    for i, run in enumerate(runs):
        x = np.sort(run.compute_s) * 1e3
        ax.plot(x, np.arange(1, len(x) + 1) / len(x), label=f"mode {i}: {_knob_text(run.knobs)}")
    ax.axhline(0.9, color="grey", lw=0.8, ls=":", label="p90 (delta: p90 of the free run)")
    x_max = max(float(np.percentile(r.compute_s, 99.5)) for r in runs) * 1e3 * 1.2
    worst = max(float(r.compute_s.max()) for r in runs) * 1e3
    ax.set_xlim(0, x_max)
    ax.set_xlabel(f"compute time per frame [ms] (axis to 1.2 x the largest p99.5; max {worst:.1f} ms)")
    ax.set_ylabel("CDF")
    ax.set_title("Compute time per mode")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6.5, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
