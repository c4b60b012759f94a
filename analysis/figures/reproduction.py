"""Figures of ``cutin-acc reproduce`` (matplotlib, no files written here).

The tables come from :mod:`analysis.measures.reproduction`; the study's reported
values (:data:`analysis.measures.reproduction.STUDY_CLAIMS`) are drawn as black
crosses where it gives one.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.measures.reproduction import STUDY_CLAIMS  # noqa: E402

__all__ = [
    "delay_figure",
    "anticipation_figure",
    "severity_figure",
    "followers_figure",
    "spacing_deviation_figure",
    "grid_figure",
    "high_risk_figure",
    "surface_figure",
    "inverse_ttc_figure",
]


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
    labels = list(dict.fromkeys(curves.response))
    fig, axes = plt.subplots(1, len(labels), figsize=(4.2 * len(labels), 3.8), sharey=True, squeeze=False)
    axes = axes[0]
    for ax, label in zip(axes, labels):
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
    for k, label in enumerate(dict.fromkeys(curves.response)):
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
    labels = list(dict.fromkeys(severity.response))
    fig, axes = plt.subplots(
        len(labels),
        len(anticipations),
        figsize=(3.6 * len(anticipations) + 1.0, 3.0 * len(labels)),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    image = None
    for i, label in enumerate(labels):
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
            if i == len(labels) - 1:
                ax.set_xlabel("cut-in Δs_c (m)")
            if j == 0:
                ax.set_ylabel("cut-in Δv_c (m/s)")
    if image is not None:
        fig.colorbar(image, ax=axes, label="collision probability", shrink=0.8)
    fig.suptitle(title)
    return fig


# --------------------------------------------------------------------------- §3.1-§3.4 (analysis.measures.study_experiments)


def followers_figure(runs: dict, title: str) -> Figure:
    """§3.1 (Fig. 3): position, speed and gap of the follower (a line per follower) against time."""
    fig, axes = plt.subplots(1, 3, figsize=(13.0, 3.8))
    first = next(iter(runs.values()))
    axes[0].plot(first.t, first.cutin_position, "k--", lw=1, label="cut-in vehicle")
    axes[1].plot(first.t, first.cutin_speed, "k--", lw=1, label="cut-in vehicle")
    for k, (label, sol) in enumerate(runs.items()):
        gap = f"min gap {sol.outcome.min_gap:.2f} m"
        axes[0].plot(sol.t, sol.follower_position, color=f"C{k}", label=label)
        axes[1].plot(sol.t, sol.follower_speed, color=f"C{k}", label=label)
        axes[2].plot(sol.t, sol.gap, color=f"C{k}", label=f"{label}: {gap}")
    for ax, name in zip(axes, ("position (m)", "speed (m/s)", "gap (m)")):
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.axvline(0.0, color="0.6", lw=0.8)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def spacing_deviation_figure(frame: pd.DataFrame, labels: dict[int, str], title: str) -> Figure:
    """§3.2 (Fig. 4): spacing deviation against time, a panel per set, a line per delay θ."""
    sets = list(dict.fromkeys(frame["set"]))
    fig, axes = plt.subplots(1, len(sets), figsize=(5.5 * len(sets), 3.8), squeeze=False)
    for ax, m in zip(axes[0], sets):
        mine = frame[frame["set"] == m]
        for k, (delay, line) in enumerate(mine.groupby("delay_s")):
            ax.plot(line.t_s, line.spacing_deviation_m, color=f"C{k}", label=f"θ = {delay:g} s")
        ax.set_ylim(-30, 30)
        ax.set_title(labels.get(m, f"set {m}"), fontsize=9)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel("spacing deviation Δs (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _heat(ax, table: pd.DataFrame, vmin: float, vmax: float, cmap: str):
    x, y = table.columns.to_numpy(), table.index.to_numpy()
    return ax.pcolormesh(x, y, table.to_numpy(), shading="nearest", vmin=vmin, vmax=vmax, cmap=cmap)


def grid_figure(frame: pd.DataFrame, grid: str, response: str, title: str) -> Figure:
    """§3.3 (Figs. 6-9): collision probability per (θ, φ) (top) and its reduction by φ (bottom)."""
    mine = frame[(frame.grid == grid) & (frame.response == response)]
    configurations = list(dict.fromkeys(zip(mine.delay_s, mine.anticipation_s)))
    fig, axes = plt.subplots(
        2,
        len(configurations),
        figsize=(3.4 * len(configurations) + 1.2, 7.0),
        squeeze=False,
        layout="constrained",
    )
    who = "c" if grid == "cutin" else "l"
    images = [None, None]
    for j, (d, a) in enumerate(configurations):
        cells = mine[(mine.delay_s == d) & (mine.anticipation_s == a)]
        for i, (column, vmin, cmap) in enumerate(
            (("collision_probability", 0.0, "magma_r"), ("reduction_vs_no_anticipation", -1.0, "viridis"))
        ):
            ax = axes[i, j]
            if i == 1 and a == 0:
                ax.axis("off")  # no change to show: φ = 0 is the reference
                continue
            table = cells.pivot(
                index="speed_difference_mps", columns="spacing_deviation_m", values=column
            ).sort_index()
            images[i] = _heat(ax, table, vmin, 1.0 if i == 0 else 0.0, cmap) or images[i]
            ax.set_title(f"θ = {d:g} s, φ = {a:g} s" + ("" if i == 0 else ": change"), fontsize=9)
            ax.set_xlabel(f"Δs_{who} (m)")
            if j == 0:
                ax.set_ylabel(f"Δv_{who} (m/s)")
    fig.colorbar(images[0], ax=axes[0].tolist(), label="collision probability", shrink=0.9)
    fig.colorbar(images[1], ax=axes[1].tolist(), label="relative change vs φ = 0", shrink=0.9)
    fig.suptitle(f"{title}: {response}")
    return fig


def high_risk_figure(runs: dict[float, object], title: str) -> Figure:
    """§3.3 (Fig. 10): the gap against time, a line per anticipation φ."""
    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    for k, (phi, sol) in enumerate(runs.items()):
        o = sol.outcome
        what = f"collision at {o.ttc:.2f} s" if o.collision else f"min gap {o.min_gap:.2f} m"
        ax.plot(sol.t, sol.gap, color=f"C{k}", label=f"φ = {phi:g} s: {what}")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("gap to the cut-in vehicle (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


def surface_figure(surface: pd.DataFrame, response: str, title: str) -> Figure:
    """§3.4 (Fig. 11): collision probability over θ × φ, a panel per manoeuvre."""
    mine = surface[surface.response == response]
    names = list(dict.fromkeys(mine.manoeuvre))
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names) + 1.2, 3.6), squeeze=False, sharey=True)
    image = None
    for ax, name in zip(axes[0], names):
        table = mine[mine.manoeuvre == name].pivot(
            index="anticipation_s", columns="delay_s", values="collision_probability"
        )
        image = _heat(ax, table.sort_index(), 0.0, 1.0, "magma_r")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("θ (s)")
    axes[0, 0].set_ylabel("φ (s)")
    fig.colorbar(image, ax=axes[0].tolist(), label="collision probability", shrink=0.9)
    fig.suptitle(f"{title}: {response}")
    return fig


def inverse_ttc_figure(cdf: pd.DataFrame, response: str, title: str) -> Figure:
    """§3.4 (Fig. 12): the CDF of 1/TTC, a panel per manoeuvre, a line per (θ, φ)."""
    mine = cdf[cdf.response == response]
    names = list(dict.fromkeys(mine.manoeuvre))
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.6), squeeze=False, sharey=True)
    for ax, name in zip(axes[0], names):
        for k, ((d, a), line) in enumerate(
            mine[mine.manoeuvre == name].groupby(["delay_s", "anticipation_s"])
        ):
            ax.step(
                line.inverse_ttc_per_s, line.cdf, where="post", color=f"C{k % 10}", label=f"θ={d:g}, φ={a:g}"
            )
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("1/TTC (1/s)")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("C(γ) = P(1/TTC ≤ γ)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{title}: {response}")
    fig.tight_layout()
    return fig
