"""Tables and figures from a batch's results table (pure: DataFrames in, DataFrames and Figures out).

The results table has one row per run (docs/design.md §4.4; see
:mod:`runner.batches.store`). The study's stochastic measures over M runs
(parameter sets, seeds and any axes not shown) are

* the collision probability ``#{collision}/M``,
* ``E[1/t*]``, the mean inverse time to collision (0 for a run without
  collision, since ``t* = ∞``),
* the CDF of the inverse TTC ``C(γ) = #{1/t* <= γ}/M``.

Only runs with status ``ok`` enter them; failed runs are counted apart.
Figures are :class:`matplotlib.figure.Figure` objects built without pyplot
(no global state, no display needed); the caller saves them.

Examples
--------
>>> import pandas as pd
>>> runs = pd.DataFrame({"engine": ["analytic"] * 4, "status": ["ok"] * 4,
...                      "sensing.delay": [0.0, 0.0, 0.3, 0.3],
...                      "collision": [False, False, True, False],
...                      "ttc": [None, None, 2.0, None]})
>>> collision_probability(runs, ["sensing.delay"])[["sensing.delay", "collision_probability"]]
   sensing.delay  collision_probability
0            0.0                    0.0
1            0.3                    0.5
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from analysis.engine.outcome import inverse_ttc as outcome_inverse_ttc

__all__ = [
    "POOLED_COLUMNS",
    "report_axes",
    "ok_runs",
    "inverse_ttc",
    "run_counts",
    "collision_probability",
    "engine_agreement",
    "format_probability_table",
    "heatmap_figure",
    "curve_figure",
    "inverse_ttc_cdf_figure",
    "report_contents",
]

#: Inputs the measures are taken over (pooled), never shown as an axis.
POOLED_COLUMNS = ("param_set", "seed", "predicted")
_ENGINE_STYLE = {"analytic": "-", "sumo": "--"}


def report_axes(results: pd.DataFrame, axes: Sequence[str]) -> list[str]:
    """The swept axes worth showing: in ``results`` and with at least two values."""
    return [a for a in axes if a in results.columns and a not in POOLED_COLUMNS and results[a].nunique() > 1]


def ok_runs(results: pd.DataFrame) -> pd.DataFrame:
    """The runs with status ``ok``."""
    return results[results["status"] == "ok"]


def inverse_ttc(results: pd.DataFrame) -> pd.Series:
    """``1/t*`` per run (1/s) by :func:`analysis.engine.outcome.inverse_ttc`: 0 without collision
    (``t* = ∞``), ``inf`` for a collision at the cut-in instant (``t* = 0``), NaN for a failed run."""
    ttc = pd.to_numeric(results["ttc"], errors="coerce").astype(float)
    collision = results["collision"].astype("boolean").fillna(False).astype(bool)
    value = pd.Series(outcome_inverse_ttc(ttc.where(collision).to_numpy()), index=results.index)
    value[results["status"] != "ok"] = np.nan
    return value


def run_counts(results: pd.DataFrame) -> pd.DataFrame:
    """Runs per engine: ``ok``, ``failed`` and ``total``."""
    counts = results.groupby(["engine", "status"]).size().unstack("status", fill_value=0)
    for status in ("ok", "failed"):
        if status not in counts.columns:
            counts[status] = 0
    counts = counts[["ok", "failed"]]
    counts["total"] = counts["ok"] + counts["failed"]
    counts.columns.name = None
    return counts.reset_index()


def collision_probability(results: pd.DataFrame, by: Sequence[str]) -> pd.DataFrame:
    """Stochastic measures per engine and per value of the ``by`` columns.

    Parameters
    ----------
    results : pandas.DataFrame
        The results table.
    by : sequence of str
        Columns to group by (in addition to ``engine``); empty for one row per engine.

    Returns
    -------
    pandas.DataFrame
        Columns ``engine``, ``*by``, ``n_runs`` (ok runs), ``n_failed``,
        ``n_collisions``, ``collision_probability`` and ``mean_inverse_ttc``
        (E[1/t*], 1/s); sorted by the group keys.
    """
    keys = ["engine", *by]
    frame = results.assign(
        _ok=results["status"] == "ok",
        _collision=(results["status"] == "ok") & results["collision"].astype("boolean").fillna(False),
        _inverse_ttc=inverse_ttc(results),
    )
    grouped = frame.groupby(keys, sort=True, dropna=False)
    table = pd.DataFrame(
        {
            "n_runs": grouped["_ok"].sum().astype(int),
            "n_failed": (grouped["_ok"].size() - grouped["_ok"].sum()).astype(int),
            "n_collisions": grouped["_collision"].sum().astype(int),
            "mean_inverse_ttc": grouped["_inverse_ttc"].mean(),
        }
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        table["collision_probability"] = table["n_collisions"] / table["n_runs"].where(table["n_runs"] > 0)
    table = table.reset_index()
    return table[[*keys, "n_runs", "n_failed", "n_collisions", "collision_probability", "mean_inverse_ttc"]]


def engine_agreement(results: pd.DataFrame, by: Sequence[str] = ()) -> pd.DataFrame:
    """Analytic against SUMO on the same cases (``case_key``), both ok.

    Returns
    -------
    pandas.DataFrame
        Per value of ``by``: ``n_cases``, ``collision_agreement`` (fraction
        of cases where both engines agree on collision),
        ``mean_abs_min_gap_difference`` (m) and ``max_abs_min_gap_difference`` (m).
    """
    ok = ok_runs(results)
    analytic = ok[ok["engine"] == "analytic"].set_index("case_key")
    sumo = ok[ok["engine"] == "sumo"].set_index("case_key")
    common = analytic.index.intersection(sumo.index)
    pairs = pd.DataFrame(
        {
            "agree": analytic.loc[common, "collision"].astype(bool)
            == sumo.loc[common, "collision"].astype(bool),
            "gap_difference": (analytic.loc[common, "min_gap"] - sumo.loc[common, "min_gap"]).abs(),
        },
        index=common,
    )
    for column in by:
        pairs[column] = analytic.loc[common, column]
    groups = pairs.groupby(list(by), sort=True) if by else [((), pairs)]
    rows = []
    for value, group in groups:
        value = value if isinstance(value, tuple) else (value,)
        rows.append(
            {
                **dict(zip(by, value)),
                "n_cases": len(group),
                "collision_agreement": group["agree"].mean() if len(group) else np.nan,
                "mean_abs_min_gap_difference": group["gap_difference"].mean() if len(group) else np.nan,
                "max_abs_min_gap_difference": group["gap_difference"].max() if len(group) else np.nan,
            }
        )
    return pd.DataFrame(rows)


def format_probability_table(table: pd.DataFrame, axis: str) -> str:
    """Collision probability per value of ``axis`` (rows) and engine (columns) as text."""
    wide = table.pivot(index=axis, columns="engine", values="collision_probability")
    counts = table.pivot(index=axis, columns="engine", values="n_runs")
    engines = list(wide.columns)
    labels = [_label(v) for v in wide.index]
    width = max([len(axis), *map(len, labels)])
    lines = [f"{axis:<{width}}  " + "  ".join(f"{e:>18}" for e in engines)]
    for label, (_, row) in zip(labels, wide.iterrows()):
        cells = []
        for e in engines:
            p, n = row[e], counts.loc[row.name, e]
            cells.append(f"{'-' if pd.isna(p) else f'{p:.3f}':>7} (n={int(n) if pd.notna(n) else 0:>6})")
        lines.append(f"{label:<{width}}  " + "  ".join(f"{c:>18}" for c in cells))
    return "\n".join(lines)


def _label(value: object) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _numeric(values: pd.Series) -> bool:
    return pd.api.types.is_numeric_dtype(values) and not pd.api.types.is_bool_dtype(values)


def heatmap_figure(results: pd.DataFrame, x: str, y: str) -> Figure:
    """Collision probability over two axes, one panel per engine.

    Each cell pools the runs with that pair of values (parameter sets,
    seeds, other axes). Cells are evenly spaced in sweep-value order and
    labelled with the values; the number in a cell is its probability.
    """
    table = collision_probability(results, [x, y])
    engines = sorted(table["engine"].unique())
    x_values = sorted(table[x].unique())
    y_values = sorted(table[y].unique())
    fig = Figure(figsize=(1.0 + 4.2 * len(engines), 3.8), layout="constrained")
    axes = fig.subplots(1, len(engines), squeeze=False)[0]
    image = None
    for ax, engine in zip(axes, engines):
        grid = (
            table[table["engine"] == engine]
            .pivot(index=y, columns=x, values="collision_probability")
            .reindex(index=y_values, columns=x_values)
        )
        image = ax.imshow(
            grid.to_numpy(dtype=float), origin="lower", aspect="auto", vmin=0.0, vmax=1.0, cmap="viridis"
        )
        ax.set_xticks(
            range(len(x_values)), [_label(v) for v in x_values], rotation=45 if len(x_values) > 8 else 0
        )
        ax.set_yticks(range(len(y_values)), [_label(v) for v in y_values])
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        ax.set_title(f"P(collision), {engine}")
        if len(x_values) * len(y_values) <= 80:
            for (i, j), p in np.ndenumerate(grid.to_numpy(dtype=float)):
                if np.isfinite(p):
                    ax.text(
                        j,
                        i,
                        f"{p:.2f}",
                        ha="center",
                        va="center",
                        fontsize=7,
                        color="white" if p < 0.5 else "black",
                    )
    fig.colorbar(image, ax=list(axes), label="collision probability")
    return fig


def curve_figure(results: pd.DataFrame, x: str, group: str | None = None) -> Figure:
    """Collision probability against one axis; a line per engine (and per value of ``group``).

    The study's Figs. 6, 8 and 11 are views of this kind (the probability
    against delay or anticipation, a line per manoeuvre or delay).
    """
    by = [x] if group is None else [x, group]
    table = collision_probability(results, by)
    numeric = _numeric(table[x])
    order = sorted(table[x].unique())
    position = {v: i for i, v in enumerate(order)}
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    colours = {}
    if group is not None:
        colours = {g: f"C{i % 10}" for i, g in enumerate(sorted(table[group].unique()))}
    for keys, part in table.groupby(["engine"] if group is None else ["engine", group], sort=True):
        engine = keys[0]
        part = part.sort_values(x)
        xs = part[x].to_numpy(dtype=float) if numeric else [position[v] for v in part[x]]
        label = engine if group is None else f"{engine}, {group} = {_label(keys[1])}"
        ax.plot(
            xs,
            part["collision_probability"],
            _ENGINE_STYLE.get(engine, "-"),
            marker="o",
            markersize=3,
            color=None if group is None else colours[keys[1]],
            label=label,
        )
    if not numeric:
        ax.set_xticks(range(len(order)), [_label(v) for v in order])
    ax.set_xlabel(x)
    ax.set_ylabel("collision probability")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def inverse_ttc_cdf_figure(results: pd.DataFrame, by: str | None = None) -> Figure:
    """Empirical CDF of the inverse TTC, ``C(γ) = #{1/t* <= γ}/M``, per engine (and value of ``by``).

    ``C(0)`` is the fraction of runs without collision; the curve reaches 1
    at the largest ``1/t*``, or stays below 1 by the fraction of collisions at
    the cut-in instant (``1/t* = ∞``).
    """
    ok = ok_runs(results).assign(_inverse_ttc=lambda d: inverse_ttc(d))
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    keys = ["engine"] if by is None else ["engine", by]
    groups = list(ok.groupby(keys, sort=True))
    finite = ok["_inverse_ttc"][np.isfinite(ok["_inverse_ttc"])]
    gamma_max = max([float(finite.max()) if len(finite) else 0.0, 1e-3]) * 1.05
    for i, (key, part) in enumerate(groups):
        key = key if isinstance(key, tuple) else (key,)
        values = np.sort(part["_inverse_ttc"].to_numpy(dtype=float))
        finite_values = values[np.isfinite(values)]
        cdf = np.arange(1, finite_values.size + 1) / values.size
        xs = np.concatenate([[0.0], finite_values, [gamma_max]])
        ys = np.concatenate([[np.mean(values <= 0.0)], cdf, [finite_values.size / values.size]])
        label = key[0] if by is None else f"{key[0]}, {by} = {_label(key[1])}"
        ax.step(
            xs, ys, where="post", linestyle=_ENGINE_STYLE.get(key[0], "-"), color=f"C{i % 10}", label=label
        )
    ax.set_xlabel("γ = 1/t* (1/s)")
    ax.set_ylabel("C(γ) = #{1/t* ≤ γ} / M")
    ax.set_xlim(0.0, gamma_max)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, alpha=0.3)
    if groups:
        ax.legend(fontsize=7)
    return fig


def _slug(column: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", column).strip("-")


def report_contents(
    results: pd.DataFrame, axes: Sequence[str], max_group_values: int = 8
) -> tuple[dict[str, pd.DataFrame], dict[str, Figure]]:
    """Every table and figure of a batch report.

    Parameters
    ----------
    results : pandas.DataFrame
        The results table.
    axes : sequence of str
        The sweep's scenario axes (columns), in sweep order; those with one
        value are left out (see :func:`report_axes`).
    max_group_values : int
        An axis with at most this many values also splits curves and 1/TTC
        CDFs into one line per value.

    Returns
    -------
    tables : dict of str to DataFrame
        ``runs`` (counts), ``collision_probability`` (overall),
        ``collision_by_<axis>``, ``collision_by_<x>_<y>``,
        ``engine_agreement`` (both engines), ``failed_runs`` (if any).
    figures : dict of str to Figure
        ``curve_<axis>``, ``curve_<axis>_by_<other>``, ``heatmap_<x>_<y>``,
        ``inverse_ttc_cdf`` and ``inverse_ttc_cdf_by_<axis>``.
    """
    shown = report_axes(results, axes)
    small = [a for a in shown if results[a].nunique() <= max_group_values]
    tables: dict[str, pd.DataFrame] = {
        "runs": run_counts(results),
        "collision_probability": collision_probability(results, []),
    }
    figures: dict[str, Figure] = {}
    for axis in shown:
        tables[f"collision_by_{_slug(axis)}"] = collision_probability(results, [axis])
        figures[f"curve_{_slug(axis)}"] = curve_figure(results, axis)
        for group in small:
            if group != axis:
                figures[f"curve_{_slug(axis)}_by_{_slug(group)}"] = curve_figure(results, axis, group)
    for x, y in itertools.combinations(shown, 2):
        tables[f"collision_by_{_slug(x)}_{_slug(y)}"] = collision_probability(results, [x, y])
        figures[f"heatmap_{_slug(x)}_{_slug(y)}"] = heatmap_figure(results, x, y)
    if len(ok_runs(results)):
        figures["inverse_ttc_cdf"] = inverse_ttc_cdf_figure(results)
        for axis in small:
            figures[f"inverse_ttc_cdf_by_{_slug(axis)}"] = inverse_ttc_cdf_figure(results, axis)
    if {"analytic", "sumo"} <= set(results["engine"].unique()):
        tables["engine_agreement"] = engine_agreement(results)
        for axis in shown:
            tables[f"engine_agreement_by_{_slug(axis)}"] = engine_agreement(results, [axis])
    failed = results[results["status"] != "ok"]
    if len(failed):
        keep = [c for c in failed.columns if c not in ("collision", "ttc", "min_gap", "t_min_gap")]
        tables["failed_runs"] = failed[keep]
    return tables, figures
