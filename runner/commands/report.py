"""``cutin-acc report``: tables (CSV) and figures (PNG) from a batch's results folder."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from runner.commands.common import add_dpi_argument

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> None:
    """Register ``report``."""
    parser = subparsers.add_parser(
        "report",
        help="tables and figures from a batch's results: collision-probability heatmaps, curves, 1/TTC CDFs",
        description=(
            "Read the results of `cutin-acc batch` in DIR and write, for the swept axes: the "
            "collision probability and E[1/TTC] per value of each axis and pair of axes (CSV), "
            "curves of the collision probability over each axis (a line per engine and per value "
            "of another axis, as in the study's Figs. 6, 8 and 11), heatmaps over each pair of "
            "axes, and the CDF of 1/TTC (PNG). Parameter sets and seeds are pooled. With both "
            "engines, the agreement of analytic and SUMO on the same cases; failed runs with "
            "their errors in failed_runs.csv."
        ),
    )
    parser.add_argument("results", metavar="DIR", help="a results folder written by `cutin-acc batch`")
    parser.add_argument("--out", metavar="FOLDER", help="where to write the report (default: DIR/report)")
    parser.add_argument(
        "--axes",
        nargs="+",
        metavar="AXIS",
        help="only these swept axes (results columns such as sensing.delay), in this order",
    )
    add_dpi_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the files written and the totals as JSON")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``report``."""
    import matplotlib

    matplotlib.use("Agg")

    from analysis.measures.batch_report import collision_probability, report_contents, run_counts
    from runner.batches.store import CorruptResultsError, ResultsFolder
    from runner.commands.common import UserError, output_folder

    if args.axes:
        twice = next((a for i, a in enumerate(args.axes) if a in args.axes[:i]), None)
        if twice is not None:
            raise UserError(f"--axes {twice!r} is given twice")
    folder = ResultsFolder(args.results)
    if not folder.exists():
        raise UserError(f"{args.results} is not a batch results folder (no manifest.json)")
    if args.out:
        out = output_folder(args.out)
    else:
        out = output_folder(folder.root / "report", option="the report folder")
    try:
        manifest = folder.read_manifest()
        if not folder.result_parts():
            raise UserError(f"{args.results} holds no finished runs yet")
        results = folder.read()
    except CorruptResultsError as exc:
        raise UserError(str(exc)) from None
    axes = manifest.get("axes", [])
    if args.axes:
        unknown = [a for a in args.axes if a not in results.columns]
        if unknown:
            raise UserError(
                f"--axes {unknown[0]!r} is not a column of the results; swept axes: {', '.join(axes) or 'none'}"
            )
        axes = args.axes
    out.mkdir(parents=True, exist_ok=True)
    tables, figures = report_contents(results, axes)
    written = []
    for name, table in tables.items():
        path = out / f"{name}.csv"
        table.to_csv(path, index=False)
        written.append(path)
    for name, figure in figures.items():
        path = out / f"{name}.png"
        figure.savefig(path, dpi=args.dpi)
        written.append(path)
    planned, incomplete = _completeness(manifest, len(results), folder.root)
    if args.json:
        json.dump(
            {
                "results": str(folder.root),
                "report": str(out),
                "files": [str(p) for p in written],
                "runs": run_counts(results).to_dict(orient="records"),
                "planned_runs": planned,
                "finished_runs": len(results),
                "incomplete": incomplete,
            },
            sys.stdout,
            indent=2,
        )
        sys.stdout.write("\n")
        return 0
    totals = run_counts(results)
    overall = collision_probability(results, [])
    sweep = manifest["sweep"].get("name", "?") if isinstance(manifest.get("sweep"), dict) else "?"
    of_planned = "" if planned is None else f" of {planned} planned"
    print(f"sweep {sweep!r}: {len(results)}{of_planned} runs finished, in {folder.root}")
    if incomplete:
        print(f"  {incomplete}")
    for row, prob in zip(totals.itertuples(), overall.itertuples()):
        print(
            f"  {row.engine}: {row.ok} ok, {row.failed} failed; collision probability {prob.collision_probability:.3f}"
        )
    print(f"wrote {len(tables)} tables and {len(figures)} figures to {out}:")
    for path in written:
        print(f"  {path.name}")
    return 0


#: How the last batch session ended, for a report of an incomplete batch.
_SESSION_END = {
    "running": "is still running, or was killed",
    "interrupted": "was interrupted",
    "error": "stopped on an error",
    "finished": "finished (a results part was removed since)",
}


def _completeness(manifest: dict, n_finished: int, root: Path) -> tuple[int | None, str | None]:
    """The sweep's planned runs, and, if fewer have finished, how the last session ended and how to go on.

    ``(None, None)`` for a manifest that does not say how many runs were planned.
    """
    from runner.commands.common import resume_command

    sweep = manifest.get("sweep") if isinstance(manifest.get("sweep"), dict) else {}
    try:
        planned = int(sweep["n_runs"])
    except (KeyError, TypeError, ValueError):
        return None, None
    if n_finished >= planned:
        return planned, None
    sessions = manifest.get("sessions") or [{}]  # a batch records its session before its first results part
    last = sessions[-1] if isinstance(sessions[-1], dict) else {}
    status = last.get("status", "unknown")
    ended = _SESSION_END.get(status, f"ended {status!r}")
    return planned, (
        f"incomplete: {planned - n_finished} runs missing; the last batch (started {last.get('started', '?')}) "
        f"{ended}. Continue with: {resume_command(sweep.get('path') or 'SPEC', root)}"
    )
