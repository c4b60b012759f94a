"""Figures of delay stability over a parameter catalogue (matplotlib, no pyplot).

The figures are :class:`matplotlib.figure.Figure` objects built without
pyplot (so no GUI backend is touched); ``fig.savefig("x.png")`` renders them
with Agg. The caller saves; nothing here writes files.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from acc_controller.catalogue import ParameterCatalogue

__all__ = ["stability_figure"]

_STABLE, _UNSTABLE = "#1f77b4", "#d62728"


def _scatter(ax, x, y, stable, xlabel, ylabel):
    ax.scatter(x[stable], y[stable], s=9, c=_STABLE, label="stable", alpha=0.7, linewidths=0)
    ax.scatter(x[~stable], y[~stable], s=14, c=_UNSTABLE, marker="x", label="unstable", linewidths=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)


def stability_figure(
    catalogue: ParameterCatalogue,
    delay: float,
    delays: np.ndarray,
    rightmost_real: np.ndarray,
    stable: np.ndarray,
    margin: np.ndarray,
) -> Figure:
    """Rightmost real part against delay, and where the stable parameter sets lie.

    Parameters
    ----------
    catalogue : ParameterCatalogue
        M sets.
    delay : float
        The delay θ (s) of the stable/unstable split.
    delays : numpy.ndarray
        Delays (s) of the curves, shape ``(n,)``.
    rightmost_real : numpy.ndarray
        Spectral abscissa (1/s), shape ``(M, n)``.
    stable : numpy.ndarray
        Bool, shape ``(M,)``: stable at ``delay``.
    margin : numpy.ndarray
        Delay margins (s), shape ``(M,)``; ``inf`` for delay-independent stability.

    Returns
    -------
    matplotlib.figure.Figure
        Six panels: (a) rightmost real part against θ (every set, median and
        5-95 % band); (b) share of stable sets against θ; (c)-(e) the gains and
        lag of stable and unstable sets at ``delay`` (as the study's Fig. 5);
        (f) the distribution of delay margins.
    """
    stable = np.asarray(stable, dtype=bool)
    fig = Figure(figsize=(13, 7.5), layout="constrained")
    axes = fig.subplots(2, 3)
    ax = axes[0, 0]
    for row in rightmost_real:
        ax.plot(delays, row, color="0.75", lw=0.4, alpha=0.5)
    lo, med, hi = np.nanpercentile(rightmost_real, [5, 50, 95], axis=0)
    ax.fill_between(delays, lo, hi, color=_STABLE, alpha=0.2, label="5-95 %")
    ax.plot(delays, med, color=_STABLE, lw=2, label="median")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axvline(delay, color=_UNSTABLE, lw=0.8, ls="--", label=f"θ = {delay:g} s")
    ax.set_xlabel("sensing delay θ (s)")
    ax.set_ylabel("rightmost real part (1/s)")
    ax.set_title("(a) spectral abscissa")
    ax.legend(loc="lower right", fontsize=8)

    ax = axes[0, 1]
    share = np.mean(rightmost_real < 0, axis=0)
    ax.plot(delays, 100 * share, color=_STABLE, lw=2)
    ax.axvline(delay, color=_UNSTABLE, lw=0.8, ls="--")
    ax.set_ylim(0, 105)
    ax.set_xlabel("sensing delay θ (s)")
    ax.set_ylabel("stable sets (%)")
    ax.set_title(f"(b) stable sets of {len(catalogue)}")

    title = f"at θ = {delay:g} s: {int(stable.sum())} stable, {int((~stable).sum())} unstable"
    _scatter(axes[0, 2], catalogue.ks, catalogue.kv, stable, "ks (1/s²)", "kv (1/s)")
    axes[0, 2].set_title(f"(c) {title}", fontsize=9)
    axes[0, 2].legend(fontsize=8)
    _scatter(axes[1, 0], catalogue.ka, catalogue.lag, stable, "ka", "actuation lag T_L (s)")
    axes[1, 0].set_title("(d)")
    _scatter(axes[1, 1], catalogue.time_gap, catalogue.kv, stable, "time gap τ (s)", "kv (1/s)")
    axes[1, 1].set_title("(e)")

    ax = axes[1, 2]
    finite = np.isfinite(margin)
    if finite.any():
        ax.hist(margin[finite], bins=30, color=_STABLE, alpha=0.8)
    ax.axvline(delay, color=_UNSTABLE, lw=0.8, ls="--")
    ax.set_xlabel("delay margin (s)")
    ax.set_ylabel("sets")
    n_inf = int((~finite).sum())
    ax.set_title("(f) delay margins" + (f" ({n_inf} delay-independent)" if n_inf else ""))
    return fig
