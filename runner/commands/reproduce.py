"""``cutin-acc reproduce``: the study's headline experiments, tables and figures in one folder."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict
from typing import TYPE_CHECKING

from runner.commands.analytic import add_params_argument, catalogue_from_args, refuse_overrides
from runner.commands.common import add_dpi_argument, add_set_argument, json_ready, output_folder, print_json

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["add_parser", "run", "format_headline"]

#: Scenario keys that are the experiments' axes (``--set`` refuses them, as well as ``response.*`` and ``controller.*``).
_AXES = ("sensing.delay", "sensing.anticipation")

#: The files written into ``--out``.
FILES = (
    "headline.csv",
    "curves.csv",
    "severity_map.csv",
    "collision_vs_delay.png",
    "collision_vs_anticipation.png",
    "severity_map.png",
    "summary.json",
)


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
            f"{', '.join(FILES)} into --out. About a minute on one core; --quick takes seconds."
        ),
        epilog="example: cutin-acc reproduce --out results/reproduction --quick",
    )
    parser.add_argument("--out", metavar="DIR", required=True, help="folder for the tables and figures")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="40 parameter sets and coarse grids (seconds instead of a minute)",
    )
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


def run(args: argparse.Namespace) -> int:
    """Run ``reproduce``."""
    # Imported here, not with the module, so that the command line starts fast.
    import matplotlib.pyplot as plt

    from analysis.figures_reproduction import anticipation_figure, delay_figure, severity_figure
    from analysis.reproduction import FULL_PLAN, QUICK_PLAN, collision_curves, headline_table, severity_map
    from runner.versions import software_versions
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
    base = load_scenario(args.scenario, overrides)
    catalogue = catalogue_from_args(args)
    source = "shipped catalogue" if args.params in (None, "default") else str(args.params)
    plan = QUICK_PLAN if args.quick else FULL_PLAN
    if plan.n_sets is not None and plan.n_sets < len(catalogue):
        catalogue = catalogue.subset(slice(0, plan.n_sets))
        source += f", first {plan.n_sets}"
    out.mkdir(parents=True, exist_ok=True)

    started = time.monotonic()

    def progress(message: str) -> None:
        print(f"[{time.monotonic() - started:6.1f} s] {message}", file=sys.stderr, flush=True)

    curves = collision_curves(base, catalogue, plan, progress)
    headline = headline_table(curves)
    severity = severity_map(base, catalogue, plan, progress)
    curves.to_csv(out / "curves.csv", index=False)
    headline.to_csv(out / "headline.csv", index=False)
    severity.to_csv(out / "severity_map.csv", index=False)
    what = f"{base.name} cut-in, {len(catalogue)} sets"
    figures = {
        "collision_vs_delay.png": delay_figure(curves, plan.delay_curve_anticipations, what),
        "collision_vs_anticipation.png": anticipation_figure(
            curves, plan.headline_delay, f"{what}, θ = {plan.headline_delay:g} s"
        ),
        "severity_map.png": severity_figure(severity, f"{what}, θ = {plan.headline_delay:g} s"),
    }
    for name, fig in figures.items():
        fig.savefig(out / name, dpi=args.dpi)
        plt.close(fig)
    progress("tables and figures written")
    summary = {
        "scenario": scenario_to_dict(base),
        "catalogue": {"source": source, "n_sets": len(catalogue)},
        "plan": asdict(plan),
        "quick": bool(args.quick),
        "headline": headline.to_dict(orient="records"),
        "versions": software_versions(),
        "wall_time_s": time.monotonic() - started,
        "files": [str(out / name) for name in FILES],
    }
    (out / "summary.json").write_text(json.dumps(json_ready(summary), indent=2) + "\n", encoding="utf-8")
    if args.json:
        print_json(summary)
    else:
        print(format_headline(headline, len(catalogue), source, base.name))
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
        print(f"\nwritten to {out}: {', '.join(FILES)}")
    return 0
