"""Figures of ``cutin-acc envelope`` (matplotlib, no files written here).

The values come from :mod:`analysis.measures.envelope`; the study's reading of its
sweeps (:data:`analysis.measures.envelope.STUDY_POINTS`: θ = 0.1 s -> φ = 0.4 s,
θ = 0.2 s -> φ = 0.6 s) is drawn as black crosses.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.measures.envelope import STUDY_POINTS, AnticipationNeeded, CollisionLevels, SafeBoundary  # noqa: E402

__all__ = ["needed_figure", "boundary_figure", "levels_figure"]


def needed_figure(needed: AnticipationNeeded, title: str) -> Figure:
    """φ_needed against θ, a line per prediction accuracy p, with the study's two points."""
    fig, ax = plt.subplots(figsize=(5.6, 4.0))
    for i, p in enumerate(needed.prediction_accuracies):
        ax.plot(needed.delays, needed.needed[i], "o-", ms=4, color=f"C{i}", label=f"p = {p:g}")
    for k, (theta, phi) in enumerate(STUDY_POINTS):
        ax.plot(theta, phi, "kx", ms=9, mew=2, label="study" if k == 0 else None)
    largest = [r.largest_acting for r in needed.per_delay]
    ax.plot(needed.delays, largest, ":", color="0.5", label="largest acting φ = θ - t_start")
    ax.set_xlabel("sensing delay θ (s)")
    ax.set_ylabel(f"anticipation needed for P(collision) ≤ {needed.risk:g} (s)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def boundary_figure(boundary: SafeBoundary, point: tuple[float, float], title: str) -> Figure:
    """Minimum gap over the (Δs_c, Δv_c) plane of one set, its zero line, and the scenario's point."""
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    mesh = ax.pcolormesh(
        boundary.scan,
        boundary.speed_differences,
        boundary.scan_min_gap,
        cmap="RdYlGn",
        shading="nearest",
        vmin=-10,
        vmax=10,
    )
    fig.colorbar(mesh, ax=ax, label="minimum gap (m)")
    pts = boundary.points()
    if pts.size:
        ax.plot(pts[:, 0], pts[:, 1], "k.", ms=5, label="min gap = 0 (root)")
    ax.plot(*point, "b*", ms=12, label="the scenario")
    ax.set_xlabel("cut-in spacing deviation Δs_c (m)")
    ax.set_ylabel("cut-in speed difference Δv_c (m/s)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return fig


def levels_figure(levels: CollisionLevels, point: tuple[float, float], title: str) -> Figure:
    """Collision probability over (Δs_c, Δv_c) for a catalogue with its level curves."""
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    mesh = ax.pcolormesh(
        levels.spacing_deviations,
        levels.speed_differences,
        levels.probability.T,
        cmap="Reds",
        shading="nearest",
        vmin=0,
        vmax=1,
    )
    fig.colorbar(mesh, ax=ax, label="collision probability")
    for k, level in enumerate(levels.levels):
        for j, line in enumerate(levels.curves[level]):
            ax.plot(line[:, 0], line[:, 1], "-", color=f"C{k}", label=f"P = {level:g}" if j == 0 else None)
    ax.plot(*point, "b*", ms=12, label="the scenario")
    ax.set_xlabel("cut-in spacing deviation Δs_c (m)")
    ax.set_ylabel("cut-in speed difference Δv_c (m/s)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_xlim(levels.spacing_deviations.min(), levels.spacing_deviations.max())
    ax.set_ylim(levels.speed_differences.min(), levels.speed_differences.max())
    fig.tight_layout()
    return fig
