"""The claims table: each quantitative statement of the study beside our numbers (no I/O).

Each :class:`Claim` names the statement, the study's number, how ours is read
from the results of :func:`analysis.measures.study_experiments.run_study` (and the
headline table of :func:`analysis.measures.reproduction.headline_table`), the rule that
decides agreement, and the file that holds it. Ours is given per catalogue
and per response (the linear law and the two braking bounds); the verdict is
``agree`` when every variant meets the rule, ``partly`` when some do (the
variants that do are named), ``disagree`` when none does, and ``not comparable``
when the study gives no number we have. The rules are fixed before the
numbers are read and are never tuned to agree.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = ["Claim", "CLAIMS", "claims_table"]

#: Reader: (study results of one catalogue, headline table of it, response label) -> number or None.
Reader = Callable[[dict, pd.DataFrame, str], float | None]


@dataclass(frozen=True)
class Claim:
    """One quantitative statement of the study.

    Attributes
    ----------
    statement : str
        What the study says.
    study : str
        Its number, as reported (empty when not available to us).
    read : callable
        Our number from one catalogue's results and one response label.
    rule : str
        ``near:TOL:VALUE`` (``|ours - VALUE| <= TOL``), ``zero`` (no set collides),
        ``below:VALUE``, ``above:VALUE``, or ``none`` (no study number to compare).
    where : str
        The file of ``reproduce --out DIR`` and the rows that hold ours.
    reason : str
        Why we may differ, in one line (shown when not every variant agrees).
    unit : str
        ``p`` (probability), ``%`` (relative change), ``m``, ``s``, ``n`` (count),
        ``per 334`` (a count rescaled to the study's 334 sets).
    responses : tuple of str or None
        The response labels the claim is read for (None: every response of the catalogue's grids).
    per_catalogue : bool
        False for claims on the example set alone (the same under both catalogues).
    """

    statement: str
    study: str
    read: Reader
    rule: str
    where: str
    reason: str
    unit: str = "p"
    responses: tuple[str, ...] | None = None
    per_catalogue: bool = True

    def meets(self, value: float | None) -> bool | None:
        """Whether ``value`` meets :attr:`rule` (None for ``none`` or a missing value)."""
        kind, *args = self.rule.split(":")
        if kind == "none" or value is None or np.isnan(value):
            return None
        if kind == "near":
            tol, target = map(float, args)
            return abs(value - target) <= tol
        if kind == "zero":
            return value == 0
        if kind == "below":
            return value < float(args[0])
        if kind == "above":
            return value > float(args[0])
        raise ValueError(f"unknown rule {self.rule!r}")


def _fmt(value: float | None, unit: str) -> str:
    if value is None or np.isnan(value):
        return "n/a"
    if np.isinf(value):
        return "none"
    if unit == "%":
        return f"{100 * value:+.0f} %"
    if unit == "n":
        return f"{value:.0f}"
    if unit == "per 334":
        return f"{value:.0f} of 334"
    if unit in ("m", "s"):
        return f"{value:.2f} {unit}"
    return f"{value:.3f}"


def _grid_cell(study, grid, label, delay, anticipation, column="collision_probability", where=None):
    f = study["grids"]
    cells = f[
        (f.grid == grid)
        & (f.response == label)
        & np.isclose(f.delay_s, delay)
        & np.isclose(f.anticipation_s, anticipation)
    ]
    if where is not None:
        cells = cells[where(cells)]
    return cells[column]


def _mean(grid, delay, anticipation) -> Reader:
    return lambda s, h, label: float(_grid_cell(s, grid, label, delay, anticipation).mean())


def _max(grid, delay, anticipation, where=None) -> Reader:
    return lambda s, h, label: float(_grid_cell(s, grid, label, delay, anticipation, where=where).max())


def _cell(grid, delay, anticipation, ds, dv, column="collision_probability") -> Reader:
    def read(s, h, label):
        def pick(c):
            return np.isclose(c.spacing_deviation_m.abs(), ds) & np.isclose(c.speed_difference_mps.abs(), dv)

        values = _grid_cell(s, grid, label, delay, anticipation, column, where=pick)
        return float(values.iloc[0]) if len(values) else None

    return read


def _manoeuvre_rows(frame, manoeuvre: str, label: str, delay: float, anticipation: float):
    """The rows of a §3.4 table (``surface``, ``inverse_ttc``) for one manoeuvre, response and (θ, φ)."""
    return (
        (frame.manoeuvre == manoeuvre)
        & (frame.response == label)
        & np.isclose(frame.delay_s, delay)
        & np.isclose(frame.anticipation_s, anticipation)
    )


def _surface(manoeuvre, delay, anticipation) -> Reader:
    def read(s, h, label):
        f = s["surface"]
        hit = f[_manoeuvre_rows(f, manoeuvre, label, delay, anticipation)]
        return float(hit.collision_probability.iloc[0]) if len(hit) else None

    return read


def _needed(manoeuvre, delay) -> Reader:
    def read(s, h, label):
        r = s["needed"][manoeuvre]
        j = int(np.flatnonzero(np.isclose(r.delays, delay))[0])
        return float(r.needed[0, j])

    return read


def _gap(label_of_follower) -> Reader:
    return lambda s, h, label: float(s["followers"][label_of_follower].outcome.min_gap)


def _high_risk(anticipation, what) -> Reader:
    def read(s, h, label):
        o = s["high_risk"][label][anticipation].outcome
        if what == "ttc":
            return np.inf if o.ttc is None else float(o.ttc)
        return float(o.min_gap)

    return read


def _headline(delay, anticipation, column) -> Reader:
    def read(s, h, label):
        hit = h[
            (h.response == label) & np.isclose(h.delay_s, delay) & np.isclose(h.anticipation_s, anticipation)
        ]
        return float(hit[column].iloc[0]) if len(hit) else None

    return read


def _census(which) -> Reader:
    """Stable sets at θ = 0.3 s by method ``which``, as a count per 334 sets (the study's size)."""

    def read(s, h, label):
        c = s["census"]
        stable = {"spectral": c.stable_spectral, "lambertw": c.stable_lambertw}[which]
        return float(stable.sum() * 334 / stable.size)

    return read


def _losing_sets(s, h, label) -> float:
    m = s["census"].margin
    return float(np.sum((m > 0.1) & (m < 0.2)))


def _released(manoeuvre, delay, anticipation) -> Reader:
    """Share of sets with 1/TTC = 0 (no collision) — the CDF at γ = 0 — at (θ, φ acting)."""

    def read(s, h, label):
        f = s["inverse_ttc"]
        hit = f[_manoeuvre_rows(f, manoeuvre, label, delay, anticipation) & (f.inverse_ttc_per_s == 0)]
        return float(hit.cdf.iloc[0]) if len(hit) else None

    return read


_DIP5, _NODIP5 = "Δs_c=-5 m, with dip", "Δs_c=-5 m, without dip"
_START = "the run's start (t = -1 s) limits φ to θ + 1 s"
_BOUND = "the braking bound the study does not state"
_CAT = "another catalogue (the study's 334 sets are not public)"
_STATES = "a different reading of the initial states (deviations at t = -1 s, constant-speed history)"
_F3 = (
    "the study's Table 1 case and its Fig. 3 gaps were not available to us (our `table1` is a reconstruction)"
)

#: Every claim of the table, in the study's order.
CLAIMS: tuple[Claim, ...] = (
    Claim(
        "Fig. 3: min gap, θ = 0",
        "",
        _gap("θ = 0"),
        "none",
        "followers.csv",
        _F3,
        "m",
        per_catalogue=False,
        responses=("linear",),
    ),
    Claim(
        "Fig. 3: min gap, θ = 0.3 s",
        "",
        _gap("θ = 0.3 s"),
        "none",
        "followers.csv",
        _F3,
        "m",
        per_catalogue=False,
        responses=("linear",),
    ),
    Claim(
        "Fig. 3: min gap, θ = 0.3 s, φ = 1 s",
        "",
        _gap("θ = 0.3 s, φ = 1 s"),
        "none",
        "followers.csv",
        _F3,
        "m",
        per_catalogue=False,
        responses=("linear",),
    ),
    Claim(
        "§3.2: sets stable at θ = 0.3 s (spectral)",
        "208 of 334",
        _census("spectral"),
        "near:5:208",
        "stability.csv (stable_spectral)",
        f"{_CAT}; the fitted one matches by construction",
        "n",
        responses=("all",),
    ),
    Claim(
        "§3.2: sets stable at θ = 0.3 s (Lambert W)",
        "208 of 334",
        _census("lambertw"),
        "near:5:208",
        "stability.csv (stable_lambertw)",
        f"{_CAT}; the fitted one matches by construction",
        "n",
        responses=("all",),
    ),
    Claim(
        "Fig. 4: a set losing stability between θ = 0.1 and 0.2 s (count of such sets)",
        "≥ 1",
        _losing_sets,
        "above:0",
        "stability.csv (delay_margin_s)",
        _CAT,
        "n",
        responses=("all",),
    ),
    Claim(
        "§3.3: no collision without delay, cut-in grid (max P)",
        "0",
        _max("cutin", 0.0, 0.0),
        "zero",
        "grids.csv (cutin, θ=0, φ=0)",
        _STATES,
    ),
    Claim(
        "§3.3: no collision without delay, leader grid (max P)",
        "0",
        _max("leader", 0.0, 0.0),
        "zero",
        "grids.csv (leader, θ=0, φ=0)",
        _STATES,
    ),
    Claim(
        "§3.3: cut-in grid mean P, θ = 0",
        "0",
        _mean("cutin", 0.0, 0.0),
        "near:0.005:0",
        "grid_summary.csv",
        _STATES,
    ),
    Claim(
        "§3.3: cut-in grid mean P, θ = 0.3 s",
        "0.1",
        _mean("cutin", 0.3, 0.0),
        "near:0.03:0.1",
        "grid_summary.csv",
        f"{_CAT}; {_BOUND}",
    ),
    Claim(
        "§3.3: cut-in grid mean P, θ = 0.3 s, φ = 0.6 s",
        "0.01",
        _mean("cutin", 0.3, 0.6),
        "near:0.01:0.01",
        "grid_summary.csv",
        f"{_CAT}; {_BOUND}",
    ),
    Claim(
        "§3.3: φ = θ does not remove the risk (cut-in grid max P, θ = φ = 0.3 s)",
        "> 0",
        _max("cutin", 0.3, 0.3),
        "above:0",
        "grids.csv (cutin, θ=0.3, φ=0.3)",
        f"{_CAT}; {_BOUND}",
    ),
    Claim(
        "§3.3: corner (-5, -5), θ = 0.3 s",
        "0.8",
        _cell("cutin", 0.3, 0.0, 5, 5),
        "near:0.1:0.8",
        "grids.csv (cutin, -5, -5)",
        f"{_BOUND}; {_CAT}",
    ),
    Claim(
        "§3.3: cell (-3, -3), θ = 0.3 s",
        "0.02",
        _cell("cutin", 0.3, 0.0, 3, 3),
        "near:0.02:0.02",
        "grids.csv (cutin, -3, -3)",
        f"{_CAT}; {_STATES}",
    ),
    Claim(
        "§3.3: Δv_c > -2 safe, θ = 0.3 s (max P)",
        "0",
        _max("cutin", 0.3, 0.0, where=lambda c: c.speed_difference_mps > -2),
        "zero",
        "grids.csv (cutin, Δv_c > -2)",
        f"{_CAT}; {_STATES}",
    ),
    Claim(
        "§3.3: leader grid mean P, θ = 0.3 s",
        "0.21",
        _mean("leader", 0.3, 0.0),
        "near:0.05:0.21",
        "grid_summary.csv",
        f"{_CAT}; {_BOUND}",
    ),
    Claim(
        "§3.3: leader grid mean P, φ = 0.3 s",
        "0.02",
        _mean("leader", 0.3, 0.3),
        "near:0.02:0.02",
        "grid_summary.csv",
        f"{_CAT}; {_BOUND}",
    ),
    Claim(
        "§3.3: leader grid mean P, φ = 0.6 s",
        "< 0.01",
        _mean("leader", 0.3, 0.6),
        "below:0.01",
        "grid_summary.csv",
        f"{_CAT}; {_BOUND}",
    ),
    Claim(
        "§3.3: leader grid corner (5, 5), change with φ = 0.3 s",
        "-80 %",
        _cell("leader", 0.3, 0.3, 5, 5, "reduction_vs_no_anticipation"),
        "near:0.1:-0.8",
        "grids.csv (leader, 5, 5)",
        f"{_CAT}; {_BOUND}",
        "%",
    ),
    Claim(
        "§3.3: leader grid corner (5, 5), change with φ = 0.6 s",
        "-91 %",
        _cell("leader", 0.3, 0.6, 5, 5, "reduction_vs_no_anticipation"),
        "near:0.1:-0.91",
        "grids.csv (leader, 5, 5)",
        f"{_CAT}; {_BOUND}",
        "%",
    ),
    Claim(
        "Fig. 10: collision time, high-risk case, φ = 0 (example set)",
        "near 5 s",
        _high_risk(0.0, "ttc"),
        "near:0.5:5",
        "high_risk.csv (φ=0)",
        f"{_STATES}; {_BOUND}",
        "s",
        per_catalogue=False,
    ),
    Claim(
        "Fig. 10: min gap with φ = 0.3 s (our reading)",
        "4.82 m",
        _high_risk(0.3, "gap"),
        "near:0.5:4.82",
        "high_risk.csv (φ=0.3)",
        f"{_STATES}; {_BOUND}",
        "m",
        per_catalogue=False,
    ),
    Claim(
        "Fig. 10: min gap with φ = 0.6 s (our reading)",
        "6.62 m",
        _high_risk(0.6, "gap"),
        "near:0.5:6.62",
        "high_risk.csv (φ=0.6)",
        f"{_STATES}; {_BOUND}",
        "m",
        per_catalogue=False,
    ),
    Claim(
        "Fig. 11: P, Δs_c = -5 with the dip, θ = 0.3 s, φ = 0, p = 0.997",
        "0.82",
        _surface(_DIP5, 0.3, 0.0),
        "near:0.1:0.82",
        "surface.csv",
        f"{_BOUND}; {_CAT}",
    ),
    Claim(
        "Fig. 11: P, Δs_c = -5 without the dip, θ = 0.3 s, φ = 0",
        "0.19",
        _surface(_NODIP5, 0.3, 0.0),
        "near:0.05:0.19",
        "surface.csv",
        f"{_BOUND}; {_CAT}",
    ),
    Claim(
        "Fig. 11: φ needed to remove the risk (P ≤ 0.01), θ = 0.1 s, Δs_c = -5 with dip",
        "0.4 s",
        _needed(_DIP5, 0.1),
        "near:0.1:0.4",
        "anticipation_needed.csv",
        f"{_CAT}; {_BOUND}",
        "s",
        responses=("max-braking u_b=-5",),
    ),
    Claim(
        "Fig. 11: φ needed to remove the risk (P ≤ 0.01), θ = 0.2 s, Δs_c = -5 with dip",
        "0.6 s",
        _needed(_DIP5, 0.2),
        "near:0.1:0.6",
        "anticipation_needed.csv",
        f"{_CAT}; {_BOUND}",
        "s",
        responses=("max-braking u_b=-5",),
    ),
    Claim(
        "Fig. 12: shape of the 1/TTC distribution (share with no collision, θ = 0.3 s, φ = 0.6 s)",
        "",
        _released(_DIP5, 0.3, 0.6),
        "none",
        "inverse_ttc.csv",
        "the study shows the distribution's shape without a number; the figure is inverse_ttc_*.png",
    ),
    Claim(
        "Headline: aggressive cut-in, φ = 0.6 s vs 0, θ = 0.3 s",
        "-91 %",
        _headline(0.3, 0.6, "change_vs_no_anticipation"),
        "near:0.1:-0.91",
        "headline.csv",
        f"{_CAT}; {_BOUND}",
        "%",
    ),
    Claim(
        "Headline: safe at φ = 2 s, θ = 0.3 s",
        "0",
        _headline(0.3, 2.0, "collision_probability"),
        "zero",
        "headline.csv",
        f"{_START}; {_CAT}",
    ),
)


def _short(label: str) -> str:
    return label.replace("max-braking ", "")


def claims_table(studies: dict[str, dict], headlines: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """One row per claim of :data:`CLAIMS` with ours under each catalogue of ``studies``.

    Parameters
    ----------
    studies : dict
        Catalogue name -> :func:`analysis.measures.study_experiments.run_study` result.
    headlines : dict
        Catalogue name -> :func:`analysis.measures.reproduction.headline_table` (its responses).

    Returns
    -------
    pandas.DataFrame
        ``claim``, ``study``, one ``ours (NAME)`` column per catalogue (``label value`` per
        response, ``·``-separated), ``rule``, ``where``, ``verdict``, ``reason``, and
        ``values``: (catalogue, response, number) triples.
    """
    rows = []
    names = list(studies)
    for claim in CLAIMS:
        row = {"claim": claim.statement, "study": claim.study or "not available to us"}
        values, met = [], []
        for k, name in enumerate(names):
            study, headline = studies[name], headlines[name]
            labels = list(dict.fromkeys(study["grids"].response))
            if claim.responses == ("all",):
                labels = ["all"]
            elif claim.responses is not None:
                labels = [label for label in labels if label in claim.responses] or labels[:1]
            if not claim.per_catalogue and k > 0:
                row[f"ours ({name})"] = f"as {names[0]} (example set)"
                continue
            cells = []
            for label in labels:
                value = claim.read(study, headline, label)
                values.append((name, label, value))
                met.append((name if label == "all" else f"{name} {_short(label)}", claim.meets(value)))
                cells.append(
                    _fmt(value, claim.unit)
                    if label == "all"
                    else f"{_short(label)} {_fmt(value, claim.unit)}"
                )
            row[f"ours ({name})"] = " · ".join(cells)
        decided = [(who, ok) for who, ok in met if ok is not None]
        agreeing = [who for who, ok in decided if ok]
        if not decided:
            row["verdict"], row["reason"] = "not comparable", claim.reason
        elif len(agreeing) == len(decided):
            row["verdict"], row["reason"] = "agree", "every catalogue and response meets the rule"
        elif agreeing:
            row["verdict"] = "partly"
            row["reason"] = f"only {', '.join(agreeing)}: {claim.reason}"
        else:
            row["verdict"], row["reason"] = "disagree", claim.reason
        row["rule"], row["where"], row["values"] = claim.rule, claim.where, values
        rows.append(row)
    return pd.DataFrame(rows)
