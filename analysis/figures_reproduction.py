"""Figures of ``cutin-acc reproduce`` (matplotlib, no files written here).

The tables come from :mod:`analysis.reproduction`; the study's reported
values (:data:`analysis.reproduction.STUDY_CLAIMS`) are drawn as black
crosses where it gives one.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.reproduction import RESPONSES, STUDY_CLAIMS  # noqa: E402

__all__ = ["delay_figure", "anticipation_figure", "severity_figure"]


def _study_points(delay: float | None = None, anticipation: float | None = None) -> list[tuple[float, float]]:
    """(x, collision probability) of the study's claims on one curve."""
    points = []
    for (theta, phi), (_, value) in STUDY_CLAIMS.items():
        if delay is not None and np.isclose(theta, delay):
            points.append((phi, value))
        elif anticipation is not None and np.isclose(phi, anticipation):
            points.append((theta, value))
    return points


def delay_figure(curves: pd.DataFrame, anticipations: tuple[float, ...], title: str) -> Figure:
    """Collision probability against the sensing delay θ, a panel per response, a line per φ."""
    fig, axes = plt.subplots(1, len(RESPONSES), figsize=(4.2 * len(RESPONSES), 3.8), sharey=True)
    for ax, (label, _) in zip(axes, RESPONSES):
        mine = curves[curves.response == label]
        for k, phi in enumerate(anticipations):
            line = mine[np.isclose(mine.anticipation_s, phi)].sort_values("delay_s")
            ax.plot(
                line.delay_s, line.collision_probability, "o-", ms=3, color=f"C{k}", label=f"φ = {phi:g} s"
            )
        for k, (theta, value) in enumerate(_study_points(anticipation=0.0)):
            ax.plot(theta, value, "kx", ms=8, mew=2, label="study (φ = 0)" if k == 0 else None)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("sensing delay θ (s)")
        ax.grid(alpha=0.3)
        ax.set_ylim(-0.02, 1.02)
    axes[0].set_ylabel("collision probability")
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def anticipation_figure(curves: pd.DataFrame, delay: float, title: str) -> Figure:
    """Collision probability against the anticipation φ at delay θ, a line per response."""
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    for k, (label, _) in enumerate(RESPONSES):
        mine = curves[(curves.response == label) & np.isclose(curves.delay_s, delay)].sort_values(
            "anticipation_s"
        )
        ax.plot(mine.anticipation_s, mine.collision_probability, "o-", ms=3, color=f"C{k}", label=label)
    points = _study_points(delay=delay)
    ax.plot([x for x, _ in points], [y for _, y in points], "kx", ms=8, mew=2, label="study")
    at_delay = curves[np.isclose(curves.delay_s, delay)]
    limit = float(at_delay.effective_anticipation_s.max()) if len(at_delay) else np.inf
    top = float(at_delay.anticipation_s.max()) if len(at_delay) else 0.0
    if limit < top:
        # Beyond θ - t_start the switch would come before the run's start: it acts at the start.
        ax.axvspan(limit, top, color="0.85", zorder=0)
        ax.text(
            0.5 * (limit + top), 0.55, f"acts as φ = {limit:g} s\n(switch before\nthe run's start)",
            ha="center", fontsize=8, color="0.3",
        )  # fmt: skip
    ax.set_xlabel("anticipation φ (s)")
    ax.set_ylabel("collision probability")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def severity_figure(severity: pd.DataFrame, title: str) -> Figure:
    """Heatmaps of the collision probability over Δs_c × Δv_c: rows responses, columns φ."""
    anticipations = sorted(severity.anticipation_s.unique())
    fig, axes = plt.subplots(
        len(RESPONSES),
        len(anticipations),
        figsize=(3.6 * len(anticipations) + 1.0, 3.0 * len(RESPONSES)),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    image = None
    for i, (label, _) in enumerate(RESPONSES):
        for j, phi in enumerate(anticipations):
            cell = severity[(severity.response == label) & np.isclose(severity.anticipation_s, phi)]
            table = cell.pivot(
                index="cutin_speed_difference_mps",
                columns="cutin_spacing_deviation_m",
                values="collision_probability",
            ).sort_index()
            ds, dv = table.columns.to_numpy(), table.index.to_numpy()
            ax = axes[i, j]
            image = ax.pcolormesh(
                ds, dv, table.to_numpy(), shading="nearest", vmin=0.0, vmax=1.0, cmap="magma_r"
            )
            ax.set_title(f"{label}, φ = {phi:g} s", fontsize=9)
            if i == len(RESPONSES) - 1:
                ax.set_xlabel("cut-in Δs_c (m)")
            if j == 0:
                ax.set_ylabel("cut-in Δv_c (m/s)")
    if image is not None:
        fig.colorbar(image, ax=axes, label="collision probability", shrink=0.8)
    fig.suptitle(title)
    return fig
