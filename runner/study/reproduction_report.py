"""``REPORT.md`` of ``cutin-acc reproduce``: the claims table, the SUMO cells, the figures, the timings."""

from __future__ import annotations

import pandas as pd

__all__ = ["markdown_table", "report_markdown"]


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value).replace("|", "\\|").replace("\n", " ")


def markdown_table(frame: pd.DataFrame, columns: list[str] | None = None) -> str:
    """``frame`` (its ``columns``) as a GitHub Markdown table."""
    columns = list(frame.columns) if columns is None else columns
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for _, row in frame[columns].iterrows():
        lines.append("| " + " | ".join(_cell(row[c]) for c in columns) + " |")
    return "\n".join(lines)


CLAIM_COLUMNS = ["claim", "study", "verdict", "reason", "rule", "where"]


def report_markdown(
    command: str,
    catalogues: dict[str, dict],
    claims: pd.DataFrame,
    sumo: dict[str, pd.DataFrame],
    figures: dict[str, list[tuple[str, str]]],
    timings: dict[str, float],
    quick: bool,
) -> str:
    """The report's text.

    Parameters
    ----------
    command : str
        The command line that wrote it.
    catalogues : dict
        Name -> ``{"source", "n_sets", "responses", "note"}``.
    claims : pandas.DataFrame
        :func:`analysis.measures.study_claims.claims_table`.
    sumo : dict
        Catalogue name -> :func:`runner.study.reproduction_sumo.agreement_table` (may be empty).
    figures : dict
        Catalogue name -> (caption, relative path) pairs.
    timings : dict
        Part -> wall time (s).
    quick : bool
    """
    ours = [c for c in claims.columns if c.startswith("ours (")]
    counts = claims.verdict.value_counts().to_dict()
    lines = [
        "# Reproduction of the study",
        "",
        f"Written by `{command}`"
        + (" (**--quick**: 20 sets per catalogue, coarser grids)." if quick else "."),
        "",
        "## Catalogues",
        "",
    ]
    for name, info in catalogues.items():
        responses = ", ".join(info["responses"])
        lines.append(
            f"* **{name}**: {info['source']}, {info['n_sets']} sets; responses {responses}. {info['note']}"
        )
    lines += [
        "",
        "## Claims",
        "",
        "One row per quantitative statement of the study. *Ours* is given per catalogue and response "
        "(linear law; max-braking with u_b = -5 and -3.5 m/s², the bound the study does not state). "
        "*agree*: every variant meets the rule; *partly*: the variants named do; *disagree*: none does; "
        "*not comparable*: the study's number is not available to us. The rules were fixed before the "
        "numbers were read; nothing is tuned to agree. "
        f"Verdicts: {', '.join(f'{k} {v}' for k, v in counts.items())}.",
        "",
        markdown_table(claims, ["claim", "study", *ours, "verdict", "reason"]),
        "",
        "Rules and files (`near:TOL:VALUE` is |ours − VALUE| ≤ TOL; `zero`: no set collides):",
        "",
        markdown_table(claims, ["claim", "rule", "where"]),
        "",
        "## SUMO beside the exact engine",
        "",
        "The §3.3 grids' corners and one §3.4 slice (Δs_c = -10 m with the dip, θ = 0.3 s), max-braking "
        "u_b = -5 m/s², prediction accuracy 1, through the batch runner with both engines "
        "(`sumo/corners`, `sumo/slice`: batch results folders, `cutin-acc report` reads them). "
        "Per cell: the two collision probabilities, the share of sets whose verdict agrees, the "
        "largest minimum-gap difference and the failed SUMO runs.",
        "",
    ]
    for name, table in sumo.items():
        lines += [f"### {name}", ""]
        lines.append(markdown_table(table) if len(table) else "not run (`--no-sumo`).")
        lines.append("")
    lines += ["## Figures", ""]
    for name, items in figures.items():
        lines += [f"### {name}", ""]
        for caption, path in items:
            lines += [f"**{caption}**", "", f"![{caption}]({path})", ""]
    lines += [
        "## Timings",
        "",
        markdown_table(pd.DataFrame({"part": list(timings), "wall_time_s": list(timings.values())})),
        "",
    ]
    lines.append("The machine may have been shared with other jobs while this ran.")
    return "\n".join(lines) + "\n"
