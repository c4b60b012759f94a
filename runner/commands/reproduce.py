"""``cutin-acc reproduce``: the study's headline experiments, tables and figures in one folder."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict
from typing import TYPE_CHECKING

from runner.commands.analytic import add_params_argument, refuse_overrides
from runner.commands.common import add_dpi_argument, add_set_argument, json_ready, output_folder, print_json

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["add_parser", "run", "format_headline"]

#: Scenario keys that are the experiments' axes (``--set`` refuses them, as well as ``response.*`` and ``controller.*``).
_AXES = ("sensing.delay", "sensing.anticipation")

#: The files written into ``--out/CATALOGUE/`` (one folder per catalogue).
FILES = (
    "headline.csv",
    "curves.csv",
    "severity_map.csv",
    "collision_vs_delay.png",
    "collision_vs_anticipation.png",
    "severity_map.png",
    "followers.csv",
    "followers.png",
    "stability.csv",
    "stability.png",
    "spacing_deviation.csv",
    "spacing_deviation.png",
    "grids.csv",
    "grid_summary.csv",
    "high_risk.csv",
    "high_risk.png",
    "surface.csv",
    "inverse_ttc.csv",
    "anticipation_needed.csv",
)

#: The files written into ``--out`` itself.
TOP_FILES = ("REPORT.md", "claims.csv", "summary.json")

#: Figures of ``--quick`` are drawn at most at this resolution (dpi): drawing is a third of its time.
QUICK_DPI = 60

#: The shipped catalogues ``--catalogue`` chooses from.
CATALOGUE_CHOICES = ("both", "default", "fitted")


def add_parser(subparsers) -> None:
    """Register ``reproduce``."""
    parser = subparsers.add_parser(
        "reproduce",
        help="the study's headline experiments over the parameter catalogue: tables and figures",
        description=(
            "Recompute the study's headline with the exact analytic engine over a parameter "
            "catalogue, for the linear response and max-braking with u_b = -5 and -3.5 m/s²: "
            "collision probability and E[1/TTC] against the sensing delay (Fig. 6) and against "
            "the anticipation at θ = 0.3 s (Fig. 11), over the cut-in's spacing and speed "
            "deviations (Fig. 8), and the headline table next to what the study reports. Writes "
            "Also the study's other experiments (§3.1 three followers, §3.2 stability, §3.3 both grids "
            "and the high-risk case, §3.4 the four manoeuvres over θ × φ and the 1/TTC distributions), "
            "the headline cells in SUMO through the batch runner, and REPORT.md with a claims table, "
            "under the default and the fitted catalogue. Writes REPORT.md, claims.csv, summary.json "
            "and a folder per catalogue into --out. Full run about 10 minutes; --quick under 2."
        ),
        epilog="example: cutin-acc reproduce --out results/reproduction --quick",
    )
    parser.add_argument("--out", metavar="DIR", required=True, help="folder for the tables and figures")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="20 parameter sets per catalogue, coarse grids, figures at 60 dpi (the same code paths, about a minute)",
    )
    parser.add_argument(
        "--catalogue",
        choices=CATALOGUE_CHOICES,
        default="both",
        help="the shipped catalogue(s): default, fitted (its gains' spread fitted to the study's 208/334 "
        "sets stable at θ = 0.3 s; scripts/make_catalogue.py) or both (default); --params replaces them",
    )
    parser.add_argument("--no-sumo", action="store_true", help="skip the SUMO cells (the batch runner part)")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes of the SUMO batches")
    parser.add_argument(
        "--scenario",
        default="aggressive",
        help="the base cut-in: a scenario TOML file or a shipped example (default: aggressive, "
        "the study's aggressive case Δs_c = Δv_c = -5, Δs_l = Δv_l = 5)",
    )
    add_set_argument(
        parser,
        "override a dotted key of the base scenario (e.g. --set sensing.prediction_accuracy=0.8); "
        "sensing delay, anticipation and response are the experiments' axes",
    )
    add_params_argument(parser)
    add_dpi_argument(parser)
    parser.add_argument(
        "--json", action="store_true", help="print the headline and the files written as JSON"
    )
    parser.set_defaults(func=run)


def format_headline(headline: pd.DataFrame, n_sets: int, source: str, scenario: str) -> str:
    """The headline table as text: a row per response, a column per (θ, φ), the study's claims below."""
    cases = list(dict.fromkeys(zip(headline.delay_s, headline.anticipation_s)))
    names = [f"θ={d:g}" + (f" φ={a:g}" if a else "") for d, a in cases]
    width = 18
    lines = [
        f"collision probability, {scenario} cut-in, {n_sets} parameter sets ({source})",
        f"{'response':22s}" + "".join(f"{n:>{width}s}" for n in names),
    ]
    for response, rows in headline.groupby("response", sort=False):
        cells = []
        for _, row in rows.iterrows():
            text = f"{row.collision_probability:.3f}"
            if not math.isnan(row.change_vs_no_anticipation):
                text += f" ({100 * row.change_vs_no_anticipation:+.0f} %)"
            cells.append(f"{text:>{width}s}")
        lines.append(f"{response:22s}" + "".join(cells))
    claims = headline.drop_duplicates(["delay_s", "anticipation_s"]).study_reports.tolist()
    lines.append(f"{'study reports':22s}" + "".join(f"{c or '-':>{width}s}" for c in claims))
    return "\n".join(lines)


def _slug(label: str) -> str:
    """A response label as a file-name part: ``linear``, ``ub-5``, ``ub-3.5``."""
    return label.replace("max-braking u_b=", "ub").replace(" ", "")


_LINEAR_LEFT_OUT = (
    "Under the linear law 77 of the fitted catalogue's 334 sets brake to a standstill in the aggressive "
    "cut-in at θ = 0.3 s, and the exact engine's event solver then took 107 s for that one cell "
    "(0.4 s with max-braking): the whole study would take hours."
)


def _responses_for(name: str):
    """The responses run under catalogue ``name``.

    The fitted catalogue leaves the linear law out: under it 77 of the 334 sets brake to a
    standstill in the aggressive cut-in at θ = 0.3 s, and the exact engine's event solver
    then takes 107 s for that one cell (measured), against 0.4 s with max-braking.
    """
    from analysis.measures.reproduction import RESPONSES

    return RESPONSES[1:] if name == "fitted" else RESPONSES


def _catalogues(args) -> dict:
    """Name -> (catalogue, source text) of the catalogues this run uses."""
    from pathlib import Path

    from sumo_scenarios.files import load_catalogue, shipped_catalogue_path

    if args.params not in (None, "default"):
        return {Path(args.params).stem: (load_catalogue(args.params), str(args.params))}
    names = ("default", "fitted") if args.catalogue == "both" else (args.catalogue,)
    if args.params == "default":
        names = ("default",)
    return {n: (load_catalogue(shipped_catalogue_path(n)), f"shipped {n} catalogue") for n in names}


def _followers_table(runs) -> pd.DataFrame:
    import pandas as pd

    frames = [
        pd.DataFrame(
            {
                "follower": label,
                "t_s": sol.t,
                "follower_position_m": sol.follower_position,
                "follower_speed_mps": sol.follower_speed,
                "cutin_position_m": sol.cutin_position,
                "cutin_speed_mps": sol.cutin_speed,
                "gap_m": sol.gap,
                "min_gap_m": sol.outcome.min_gap,
                "collision": sol.outcome.collision,
            }
        )
        for label, sol in runs.items()
    ]
    return pd.concat(frames, ignore_index=True)


def _high_risk_table(high_risk) -> pd.DataFrame:
    import pandas as pd

    rows = []
    for label, runs in high_risk.items():
        for phi, sol in runs.items():
            o = sol.outcome
            rows.append(
                {"response": label, "anticipation_s": phi, "collision": o.collision, "ttc_s": o.ttc,
                 "min_gap_m": o.min_gap, "t_min_gap_s": o.t_min_gap}
            )  # fmt: skip
    return pd.DataFrame(rows)


def _needed_table(needed) -> pd.DataFrame:
    import pandas as pd

    rows = []
    for name, r in needed.items():
        for j, delay in enumerate(r.delays):
            rows.append(
                {
                    "manoeuvre": name,
                    "delay_s": float(delay),
                    "prediction_accuracy": float(r.prediction_accuracies[0]),
                    "risk": r.risk,
                    "anticipation_needed_s": float(r.needed[0, j]),
                    "probability_at_needed": float(r.probability_at_needed[0, j]),
                    "probability_without": float(r.probability_without[j]),
                }
            )
    return pd.DataFrame(rows)


def _save(fig, path, dpi) -> None:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _write_study(folder, name, study, catalogue, dpi, plan) -> list[tuple[str, str]]:
    """Write one catalogue's study tables and figures; return (caption, relative path) of the figures."""
    import numpy as np

    from analysis.figures import reproduction as fr
    from analysis.figures.stability import stability_figure
    from analysis.spectrum.stability import rightmost_real_curve

    census = study["census"]
    sets = catalogue if plan.n_sets is None else catalogue.subset(slice(0, plan.n_sets))
    _followers_table(study["followers"]).to_csv(folder / "followers.csv", index=False)
    census.table(sets).to_csv(folder / "stability.csv", index=False)
    study["spacing"].to_csv(folder / "spacing_deviation.csv", index=False)
    study["grids"].to_csv(folder / "grids.csv", index=False)
    study["grid_summary"].to_csv(folder / "grid_summary.csv", index=False)
    _high_risk_table(study["high_risk"]).to_csv(folder / "high_risk.csv", index=False)
    study["surface"].to_csv(folder / "surface.csv", index=False)
    study["inverse_ttc"].to_csv(folder / "inverse_ttc.csv", index=False)
    _needed_table(study["needed"]).to_csv(folder / "anticipation_needed.csv", index=False)
    figures = []

    def put(fig, file, caption):
        _save(fig, folder / file, dpi)
        figures.append((caption, f"{name}/{file}"))

    put(fr.followers_figure(study["followers"], "§3.1: three followers, table1 case, example set"), "followers.png",
        "Fig. 3: three followers (θ = 0; θ = 0.3 s; θ = 0.3 s, φ = 1 s)")  # fmt: skip
    delays = np.round(np.linspace(0.0, 0.6, 13), 9)
    put(stability_figure(sets, 0.3, delays, rightmost_real_curve(sets, delays), census.stable_spectral,
                         census.margin), "stability.png", "Fig. 5: stable and unstable sets at θ = 0.3 s")  # fmt: skip
    loses, keeps = study["pair"]
    labels = {keeps: f"set {keeps}: margin {census.margin[keeps]:.3f} s (keeps stability)"}
    if loses is not None:
        labels[loses] = f"set {loses}: margin {census.margin[loses]:.3f} s (loses it between 0.1 and 0.2 s)"
    put(fr.spacing_deviation_figure(study["spacing"], labels, "§3.2: spacing deviation"), "spacing_deviation.png",
        "Fig. 4: spacing deviation over θ = 0.1, 0.2, 0.3 s")  # fmt: skip
    for label in dict.fromkeys(study["grids"].response):
        for grid in ("cutin", "leader"):
            put(fr.grid_figure(study["grids"], grid, label, f"§3.3 {grid} grid"), f"grid_{grid}_{_slug(label)}.png",
                f"Figs. 6-9: {grid} grid, {label}")  # fmt: skip
        put(fr.surface_figure(study["surface"], label, "§3.4 collision probability, p = 0.997"),
            f"surface_{_slug(label)}.png", f"Fig. 11: four manoeuvres over θ × φ, {label}")  # fmt: skip
        put(fr.inverse_ttc_figure(study["inverse_ttc"], label, "§3.4 distribution of 1/TTC"),
            f"inverse_ttc_{_slug(label)}.png", f"Fig. 12: 1/TTC, {label}")  # fmt: skip
    first = next(iter(study["high_risk"]))
    put(fr.high_risk_figure(study["high_risk"][first], f"§3.3 high-risk case (example set), {first}"),
        "high_risk.png", f"Fig. 10: the high-risk case, {first}")  # fmt: skip
    return figures


def _progress(started: float, message: str) -> None:
    print(f"[{time.time() - started:6.1f} s] {message}", file=sys.stderr, flush=True)


def _default_jobs() -> int:
    from runner.batches.driver import default_jobs

    return default_jobs()


def _analytic_part(task) -> dict:
    """One catalogue's headline and study experiments, tables and figures written (a worker's job)."""
    import functools

    from analysis.figures.reproduction import anticipation_figure, delay_figure, severity_figure
    from analysis.measures.reproduction import RESPONSES, collision_curves, headline_table, severity_map
    from analysis.measures.study_experiments import run_study

    name, full_catalogue, source, base, default_case, plan, study_plan, out, dpi, started = task
    progress = functools.partial(_progress, started)
    timings: dict[str, float] = {}

    def timed(part: str, since: float) -> None:
        timings[part] = time.monotonic() - since
        progress(f"{part}: {timings[part]:.1f} s")

    info, headlines, studies, figures = {}, {}, {}, {}
    args_dpi = dpi
    folder = out / name
    folder.mkdir(exist_ok=True)
    catalogue = full_catalogue
    if plan.n_sets is not None and plan.n_sets < len(catalogue):
        catalogue = catalogue.subset(slice(0, plan.n_sets))
        source += f", first {plan.n_sets}"
    responses = _responses_for(name)
    left_out = [label for label, _ in RESPONSES if label not in dict(responses)]
    info[name] = {
        "source": source,
        "n_sets": len(catalogue),
        "responses": [label for label, _ in responses],
        "note": f"Left out: {', '.join(left_out)}. {_LINEAR_LEFT_OUT}" if left_out else "",
    }
    since = time.monotonic()
    curves = collision_curves(base, catalogue, plan, progress, responses)
    headline = headline_table(curves)
    severity = severity_map(base, catalogue, plan, progress, responses)
    curves.to_csv(folder / "curves.csv", index=False)
    headline.to_csv(folder / "headline.csv", index=False)
    severity.to_csv(folder / "severity_map.csv", index=False)
    what = f"{base.name} cut-in, {len(catalogue)} sets ({name})"
    _save(
        delay_figure(curves, plan.delay_curve_anticipations, what),
        folder / "collision_vs_delay.png",
        args_dpi,
    )
    _save(anticipation_figure(curves, plan.headline_delay, f"{what}, θ = {plan.headline_delay:g} s"),
          folder / "collision_vs_anticipation.png", args_dpi)  # fmt: skip
    _save(
        severity_figure(severity, f"{what}, θ = {plan.headline_delay:g} s"),
        folder / "severity_map.png",
        args_dpi,
    )
    headlines[name] = headline
    timed(f"{name}: headline (Figs. 6, 8, 11 views)", since)

    part_times: dict[str, float] = {}
    since = time.monotonic()
    studies[name] = run_study(
        base,
        default_case,
        catalogue,
        study_plan,
        responses,
        RESPONSES[1],
        progress,
        part_times,
        time.monotonic,
    )
    for part, seconds in part_times.items():
        timings[f"{name}: {part}"] = seconds
    figures[name] = [
        ("headline: collision probability against θ", f"{name}/collision_vs_delay.png"),
        ("headline: against φ at θ = 0.3 s", f"{name}/collision_vs_anticipation.png"),
        *_write_study(folder, name, studies[name], catalogue, args_dpi, study_plan),
    ]
    timed(f"{name}: study experiments §3.1-§3.4 (with figures)", since)

    return {
        "info": info[name],
        "headline": headlines[name],
        "study": studies[name],
        "figures": figures[name],
        "timings": timings,
    }


def run(args: argparse.Namespace) -> int:
    """Run ``reproduce``."""
    # Imported here, not with the module, so that the command line starts fast.
    import pandas as pd

    from analysis.measures.reproduction import (
        FULL_PLAN,
        QUICK_PLAN,
    )
    from analysis.measures.study_claims import claims_table
    from analysis.measures.study_experiments import FULL_STUDY_PLAN, QUICK_STUDY_PLAN
    from runner.commands.common import UserError
    from runner.study.reproduction_report import report_markdown
    from runner.sumo.versions import software_versions
    from sumo_scenarios.files import load_scenario, parse_overrides, scenario_to_dict

    out = output_folder(args.out)
    overrides = parse_overrides(args.overrides)
    refuse_overrides(args, ("controller",), "the catalogue (--params) gives the controller parameters")
    refuse_overrides(
        args,
        (*_AXES, "response"),
        "the sensing delay, the anticipation and the response are the experiments' axes here; "
        "set the other keys (e.g. sensing.prediction_accuracy, time.start)",
    )
    if args.jobs is not None and not args.jobs >= 1:
        raise UserError(f"--jobs must be >= 1, got {args.jobs}")
    base = load_scenario(args.scenario, overrides)
    default_case = load_scenario("table1", overrides)
    catalogues = _catalogues(args)
    plan = QUICK_PLAN if args.quick else FULL_PLAN
    study_plan = QUICK_STUDY_PLAN if args.quick else FULL_STUDY_PLAN
    if args.quick:
        args.dpi = min(args.dpi, QUICK_DPI)
    out.mkdir(parents=True, exist_ok=True)

    started = time.time()
    clock_started = time.monotonic()
    timings: dict[str, float] = {}

    def progress(message: str) -> None:
        _progress(started, message)

    def timed(part: str, since: float) -> None:
        timings[part] = time.monotonic() - since
        progress(f"{part}: {timings[part]:.1f} s")

    studies, headlines, sumo_tables, figures, info = {}, {}, {}, {}, {}
    jobs = args.jobs or _default_jobs()
    tasks = [
        (name, catalogue, source, base, default_case, plan, study_plan, out, args.dpi, started)
        for name, (catalogue, source) in catalogues.items()
    ]
    since = time.monotonic()
    if jobs > 1 and len(tasks) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        progress(f"analytic parts: {len(tasks)} catalogues in parallel ({min(jobs, len(tasks))} processes)")
        with ProcessPoolExecutor(
            min(jobs, len(tasks)), mp_context=multiprocessing.get_context("spawn")
        ) as pool:
            parts = list(pool.map(_analytic_part, tasks))
    else:
        parts = [_analytic_part(task) for task in tasks]
    timed(
        "analytic parts (wall, catalogues in parallel)" if jobs > 1 and len(tasks) > 1 else "analytic parts",
        since,
    )
    for name, part in zip(catalogues, parts):
        info[name], headlines[name], studies[name], figures[name] = (
            part["info"], part["headline"], part["study"], part["figures"]
        )  # fmt: skip
        timings.update(part["timings"])
    for name, (full_catalogue, _) in catalogues.items():
        folder = out / name
        catalogue = full_catalogue if plan.n_sets is None else full_catalogue.subset(slice(0, plan.n_sets))
        sumo_tables[name] = pd.DataFrame()
        if not args.no_sumo:
            from runner.study.reproduction_sumo import agreement_table, run_sumo_cells

            since = time.monotonic()
            sets_csv = folder / "sets.csv"
            pd.DataFrame(catalogue.as_columns()).to_csv(sets_csv, index=False)
            progress(f"{name}: SUMO cells through the batch runner ({len(catalogue)} sets)")
            results = run_sumo_cells(folder / "sumo", sets_csv, args.jobs)
            tables = [agreement_table(r).assign(sweep=k) for k, r in results.items()]
            sumo_tables[name] = pd.concat(tables, ignore_index=True)
            sumo_tables[name].to_csv(folder / "sumo_agreement.csv", index=False)
            timed(f"{name}: SUMO cells (batch runner, both engines)", since)
    claims = claims_table(studies, headlines)
    claims.drop(columns="values").to_csv(out / "claims.csv", index=False)
    command = "cutin-acc reproduce --out DIR" + (" --quick" if args.quick else "")
    total = time.monotonic() - clock_started
    timings["total"] = total
    (out / "REPORT.md").write_text(
        report_markdown(command, info, claims, sumo_tables, figures, timings, bool(args.quick)),
        encoding="utf-8",
    )
    summary = {
        "scenario": scenario_to_dict(base),
        "catalogues": info,
        "plan": asdict(plan),
        "study_plan": asdict(study_plan),
        "quick": bool(args.quick),
        "headline": {name: h.to_dict(orient="records") for name, h in headlines.items()},
        "claims": claims.drop(columns="values").to_dict(orient="records"),
        "sumo": {name: t.to_dict(orient="records") for name, t in sumo_tables.items()},
        "versions": software_versions(),
        "timings_s": timings,
        "wall_time_s": total,
        "files": [str(out / f) for f in TOP_FILES] + [str(out / n / f) for n in catalogues for f in FILES],
    }
    (out / "summary.json").write_text(json.dumps(json_ready(summary), indent=2) + "\n", encoding="utf-8")
    if args.json:
        print_json(summary)
        return 0
    for name, headline in headlines.items():
        print(format_headline(headline, info[name]["n_sets"], info[name]["source"], base.name))
        saturated = headline[headline.effective_anticipation_s < headline.anticipation_s - 1e-12]
        for delay, phi, acting in (
            saturated[["delay_s", "anticipation_s", "effective_anticipation_s"]]
            .drop_duplicates()
            .itertuples(index=False)
        ):
            print(
                f"note: θ={delay:g} φ={phi:g} acts as φ={acting:g} s: the run starts at t={base.time.start:g} s "
                "and a switch before the start acts at the start (to anticipate earlier, start earlier: "
                "--set time.start=...; the initial deviations are those at the start)"
            )
        print()
    print("timings:")
    for part, seconds in timings.items():
        print(f"  {part:60s} {seconds:7.1f} s")
    print(f"\nclaims: {', '.join(f'{k} {v}' for k, v in claims.verdict.value_counts().items())} (REPORT.md)")
    print(f"written to {out}: {', '.join(TOP_FILES)} and {', '.join(n + '/' for n in catalogues)}")
    return 0
