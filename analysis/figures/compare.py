"""Figures of the analytic-vs-SUMO comparison (matplotlib, no files written here)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

__all__ = ["overlay_figure", "convergence_figure"]


def overlay_figure(data: pd.DataFrame, title: str) -> Figure:
    """Spacing, follower speed and acceleration of both engines against time.

    ``data`` has the columns of :attr:`runner.sumo.compare.ComparisonRun.data`.
    """
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 9.0), sharex=True)
    t = data["time"].to_numpy()
    panels = [
        ("spacing", "spacing to cut-in (m)"),
        ("follower_speed", "follower speed (m/s)"),
        ("follower_accel", "follower accel. (m/s²)"),
    ]
    for ax, (key, label) in zip(axes, panels):
        ax.plot(t, data[f"analytic_{key}"], color="C0", lw=1.8, label="analytic (exact)")
        ax.plot(t, data[f"sumo_{key}"], color="C3", lw=1.0, ls="--", label="SUMO + external ACC")
        ax.set_ylabel(label)
        ax.axvline(0.0, color="0.6", lw=0.8)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    diff = data["sumo_spacing"] - data["analytic_spacing"]
    axes[3].plot(t, diff, color="C2")
    axes[3].set_ylabel("spacing: SUMO − analytic (m)")
    axes[3].set_xlabel("time after the cut-in (s)")
    axes[3].grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def convergence_figure(
    steps: np.ndarray, errors: np.ndarray, observed: float, predicted: float, title: str
) -> Figure:
    """Log-log plot of the largest spacing difference against the step, with a slope guide."""
    steps = np.asarray(steps, dtype=float)
    errors = np.asarray(errors, dtype=float)
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.loglog(steps, errors, "o-", color="C0", label=f"measured (order {observed:.2f})")
    guide = errors[0] * (steps / steps[0]) ** predicted
    ax.loglog(steps, guide, ":", color="0.4", label=f"order {predicted:g} (predicted)")
    ax.set_xlabel("SUMO step (s)")
    ax.set_ylabel("max |spacing SUMO − analytic| (m)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return fig
