"""The profiler's figures: the error-delay curve (the report's Fig. 9) and the CDF of
compute times per mode (its Fig. 17), as PNG files (matplotlib, Agg backend)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from schemas.profile import ContractProfile  # noqa: E402
from services.vo.profiler import ModeRun  # noqa: E402


def plot_error_delay(profile: ContractProfile, path: str | Path) -> Path:
    """epsilon and sigma_x/y/z versus delta, one point per mode, labelled with #C."""
    modes = profile.modes
    d = np.array([m.delta_s for m in modes]) * 1e3
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    ax.plot(d, [m.epsilon_m for m in modes], "o-", color="k", label="epsilon (p90, inf-norm)")
    for axis, name in enumerate("xyz"):
        ax.plot(d, [m.sigma_m[axis] for m in modes], "s--", ms=4, label=f"sigma {name}")
    for m, x in zip(modes, d):
        ax.annotate(f"#C={m.knobs.n_corners}" + (" (dom.)" if m.dominated else ""), (x, m.epsilon_m),
                    textcoords="offset points", xytext=(4, 6), fontsize=8)
    ax.axvline(profile.frame_period_s * 1e3, color="r", lw=1, label="frame period")
    ax.set_xlabel("delta: p90 compute time [ms]")
    ax.set_ylabel("position error [m]")
    ax.set_title(f"Error-delay curve ({profile.name})")
    ax.set_xlim(0, max(d.max() * 1.3, 1.0))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def plot_compute_cdf(runs: list[ModeRun], path: str | Path) -> Path:
    """Empirical CDF of per-frame compute time for each knob setting."""
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    for run in runs:
        x = np.sort(run.compute_s) * 1e3
        ax.plot(x, np.arange(1, len(x) + 1) / len(x), label=f"#C={run.knobs.n_corners}")
    ax.axhline(0.9, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("compute time per frame [ms]")
    ax.set_ylabel("CDF")
    ax.set_title("Compute time per mode")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
