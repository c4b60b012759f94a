"""Figures of the traffic cut-in validation (matplotlib, no files written here)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.traffic.event_scores import CONFLICT_TTC_S, PUBLISHED_CUTINS, observed_conflict, roc_curve  # noqa: E402
from analysis.traffic.events import EventWindows  # noqa: E402

__all__ = ["min_gap_figure", "roc_figure", "inverse_ttc_figure", "time_space_figure", "distributions_figure"]


def min_gap_figure(events: pd.DataFrame) -> Figure:
    """Replayed and predicted (follower's set) minimum gap against the observed one, clean events marked."""
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.5))
    obs = events["observed_min_gap"].to_numpy(float)
    clean = events["clean"].to_numpy(bool)
    for ax, col, title in (
        (axes[0], "replay_min_gap", "replay (a): observed trajectories"),
        (axes[1], "predicted_min_gap", "prediction (b): study's manoeuvre"),
    ):
        y = events[col].to_numpy(float) if col in events else np.full(len(events), np.nan)
        ax.scatter(obs[~clean], y[~clean], s=10, color="0.6", label="flagged")
        ax.scatter(obs[clean], y[clean], s=14, color="C3", label="clean")
        finite = np.concatenate([obs[np.isfinite(obs)], y[np.isfinite(y)]])
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        ax.plot([lo, hi], [lo, hi], color="k", lw=0.8)
        ax.set_xlabel("observed minimum gap (m)")
        ax.set_ylabel("minimum gap (m)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def roc_figure(events: pd.DataFrame) -> Figure:
    """ROC of the catalogue's P(collision) and of the follower's set's 1/t* against observed conflicts."""
    fig, ax = plt.subplots(figsize=(5.0, 5.0))
    ev = events[events["predicted"].to_numpy(bool)] if "predicted" in events else events.iloc[:0]
    label = observed_conflict(ev) if len(ev) else np.zeros(0, bool)
    for col, name in (("predicted_collision_probability", "P(collision), catalogue"),
                      ("predicted_inverse_ttc", "1/t*, follower's set")):  # fmt: skip
        if len(ev) and ev[col].notna().any():
            fpr, tpr, _ = roc_curve(np.nan_to_num(ev[col].to_numpy(float), posinf=1e9), label)
            ax.plot(fpr, tpr, drawstyle="steps-post", label=name)
    ax.plot([0, 1], [0, 1], color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("false positive rate")
    ax.set_ylabel("true positive rate")
    ax.set_title(f"observed conflict: min TTC < {CONFLICT_TTC_S} s or collision", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def inverse_ttc_figure(events: pd.DataFrame) -> Figure:
    """Histograms of the observed 1/min TTC and of the predicted E[1/t*] and 1/t*."""
    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    with np.errstate(divide="ignore"):
        series = {
            "observed 1/min TTC (instantaneous)": 1.0 / events["observed_min_ttc"].to_numpy(float),
            "predicted E[1/t*] (catalogue)": events.get(
                "predicted_mean_inverse_ttc", pd.Series(dtype=float)
            ).to_numpy(float),
            "predicted 1/t* (follower's set)": events.get(
                "predicted_inverse_ttc", pd.Series(dtype=float)
            ).to_numpy(float),
        }
    finite = [v[np.isfinite(v)] for v in series.values()]
    top = max([float(v.max()) for v in finite if v.size] + [1.0])
    bins = np.linspace(0.0, top, 30)
    for (name, _), v in zip(series.items(), finite):
        if v.size:
            ax.hist(v, bins=bins, histtype="step", lw=1.4, label=f"{name} (n={v.size})")
    ax.set_xlabel("1/TTC (1/s)")
    ax.set_ylabel("events")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def time_space_figure(events: pd.DataFrame, windows: EventWindows, event: int) -> Figure:
    """Positions (Euler, as SUMO's) of the follower, the previous vehicle and the cut-in vehicle around one event."""
    e = int(event)
    h, col0 = windows.step, windows.start_column
    t = (np.arange(windows.present.shape[1]) - col0) * h
    v = windows.follower_speed[e]
    x_f = np.concatenate([[0.0], h * np.nancumsum(v[1:])])
    x_f[~windows.present[e]] = np.nan
    ahead = x_f + windows.spacing[e]
    fig, ax = plt.subplots(figsize=(7.0, 4.5))
    ax.plot(t, x_f, color="C0", label=f"follower {events.follower[e]}")
    ax.plot(
        t,
        np.where(windows.is_leader[e], ahead, np.nan),
        color="C2",
        label=f"previous {events.previous_vehicle[e]}",
    )
    ax.plot(
        t, np.where(windows.is_cutin[e], ahead, np.nan), color="C3", label=f"cut-in {events.cutin_vehicle[e]}"
    )
    ax.axvline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel(f"time after the cut-in (s; t0 = {events.time[e]:g} s)")
    ax.set_ylabel("position of the front (m, follower at t^l = 0)")
    ax.set_title(
        f"event {e}: observed min gap {events.observed_min_gap[e]:.2f} m, min TTC {events.observed_min_ttc[e]:.2f} s",
        fontsize=9,
    )
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def distributions_figure(events: pd.DataFrame) -> Figure:
    """Accepted gap and relative speed of the cut-ins, the published medians marked."""
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.0))
    gap = events["accepted_gap"].to_numpy(float)
    axes[0].hist(
        gap[np.isfinite(gap)], bins=30, color="C0", alpha=0.7, label=f"events (n={np.isfinite(gap).sum()})"
    )
    for key, style in (("human_to_human", "-"), ("human_to_av", "--")):
        ref = PUBLISHED_CUTINS[key]["median_accepted_gap_m"]
        axes[0].axvline(
            ref, color="k", ls=style, lw=1.0, label=f"WOMD median, {key.replace('_', ' ')}: {ref} m"
        )
    axes[0].axvline(
        float(np.nanmedian(gap)) if np.isfinite(gap).any() else 0.0,
        color="C3",
        lw=1.2,
        label="events' median",
    )
    axes[0].set_xlabel("accepted gap at the cut-in (m)")
    axes[0].legend(fontsize=7)
    dv = events["cutin_relative_speed"].to_numpy(float)
    axes[1].hist(dv[np.isfinite(dv)], bins=30, color="C1", alpha=0.7)
    axes[1].set_xlabel("cut-in vehicle speed - follower speed at the cut-in (m/s)")
    for ax in axes:
        ax.set_ylabel("events")
        ax.grid(alpha=0.3)
    fig.suptitle(PUBLISHED_CUTINS["source"], fontsize=8)
    fig.tight_layout()
    return fig
