"""``cutin-acc compare``: one cut-in through the analytic engine and SUMO, with agreement figures."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from runner.commands.analytic import (
    add_params_argument,
    add_seed_argument,
    catalogue_from_args,
    describe_prediction,
    refuse_overrides,
    resolved_prediction,
)
from runner.commands.common import add_scenario_arguments, print_json, scenario_from_args

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> None:
    """Register ``compare``."""
    parser = subparsers.add_parser(
        "compare",
        help="run one cut-in through both engines (analytic and SUMO) and measure their agreement",
        description=(
            "Solve the scenario exactly and simulate it in SUMO with the external ACC on the same "
            "steps; report both outcomes and the agreement: max spacing difference (m) and its time, "
            "min-gap and TTC differences, whether the collision verdicts agree. --convergence repeats "
            "the comparison at steps 0.1, 0.05, 0.02 and 0.01 s and reports the observed order of "
            "convergence next to the predicted one. --ensemble compares collision verdicts over "
            "parameter sets × a grid of cut-in conditions."
        ),
        epilog="example: cutin-acc compare aggressive --set time.step=0.01 --json --out results/cmp",
    )
    add_scenario_arguments(parser)
    parser.add_argument("--out", metavar="DIR", help="write overlay figures (PNG) and the data behind them")
    parser.add_argument("--convergence", action="store_true", help="compare at steps 0.1, 0.05, 0.02, 0.01 s")
    parser.add_argument(
        "--ensemble",
        action="store_true",
        help="verdict confusion matrix over parameter sets (--params, default catalogue) × the grid "
        "of cut-in conditions --grid (SUMO at the scenario's step)",
    )
    add_params_argument(parser)
    parser.add_argument(
        "--n-sets", type=int, default=40, metavar="N", help="ensemble: first N sets of the catalogue (40)"
    )
    parser.add_argument(
        "--grid",
        type=int,
        default=5,
        metavar="K",
        help="ensemble: K×K cut-in conditions, Δs_c and Δv_c each from -5 to 0 (default 5: 25 cases per set)",
    )
    parser.add_argument(
        "--band",
        type=float,
        metavar="M",
        help="ensemble: cases with |analytic min gap| below M metres are reported as near the "
        "boundary (default 0.5 m: 3× the largest min-gap difference of the step-0.1 s convergence "
        "study, see README)",
    )
    add_seed_argument(parser)
    parser.set_defaults(func=run)


#: ``--band`` without a value (m).
DEFAULT_BAND_M = 0.5


def _write(out: Path, name: str, comparison) -> None:
    from analysis.figures.compare import overlay_figure

    out.mkdir(parents=True, exist_ok=True)
    comparison.data.to_csv(out / f"{name}.csv", index=False)
    fig = overlay_figure(
        comparison.data,
        f"{comparison.scenario.name}: analytic vs SUMO, step {comparison.scenario.time.step:g} s",
    )
    fig.savefig(out / f"{name}.png", dpi=120)


def run(args: argparse.Namespace) -> int:
    """Run ``compare``."""
    # Imported here, not with the module, so that the command line starts fast.
    from analysis.engine.exact import InitialConditions
    from analysis.figures.compare import convergence_figure
    from runner.commands.common import UserError, output_folder
    from runner.sumo.compare import compare_scenario, convergence_study, ensemble_comparison

    if args.ensemble and args.convergence:
        raise UserError("--ensemble and --convergence are two different studies: give one")
    if args.band is not None and not args.ensemble:
        raise UserError("--band applies to --ensemble only")
    band = DEFAULT_BAND_M if args.band is None else args.band
    if not band > 0:
        raise UserError(f"--band must be > 0 m, got {args.band}")
    # Both engines get the same draw of the prediction (p < 1), the one `cutin-acc run --seed` makes.
    given = scenario_from_args(args)
    scenario, predicted = resolved_prediction(given, args.seed)
    if predicted is not None and not args.json:
        print(describe_prediction(given, args.seed, predicted))
    draw = {} if predicted is None else {"seed": args.seed, "predicted": predicted}
    out = output_folder(args.out) if args.out else None
    if args.ensemble:
        if not args.n_sets >= 1 or not args.grid >= 1:
            raise UserError(f"--n-sets and --grid must be >= 1, got {args.n_sets} and {args.grid}")
        refuse_overrides(
            args, ("controller",), "with --ensemble the catalogue gives the controller parameters"
        )
        refuse_overrides(
            args,
            ("cutin.spacing_deviation", "cutin.speed_difference"),
            "with --ensemble the grid (--grid) gives the cut-in's Δs and Δv",
        )
        catalogue = catalogue_from_args(args)
        if args.n_sets > len(catalogue):
            raise UserError(f"--n-sets {args.n_sets}: the catalogue has {len(catalogue)} sets")
        catalogue = catalogue.subset(slice(0, args.n_sets))
        values = np.linspace(-5.0, 0.0, args.grid)
        conditions = InitialConditions.cutin_grid(scenario, values, values)
        total = len(catalogue) * len(conditions)

        def progress(done: int) -> None:
            if not args.json and (done % 50 == 0 or done == total):
                print(f"\r  SUMO runs {done}/{total}", end="", file=sys.stderr, flush=True)

        result = ensemble_comparison(scenario, catalogue, conditions, band, progress)
        if not args.json:
            print(file=sys.stderr)
        if out:
            out.mkdir(parents=True, exist_ok=True)
            result.cases.to_parquet(out / "ensemble.parquet", index=False)
        data = {"scenario": scenario.name, "step": scenario.time.step, **draw, **result.to_json()}
        if args.json:
            print_json(data)
        else:
            _print_ensemble(data)
        return 0
    if args.convergence:
        study = convergence_study(scenario)
        if out:
            for h, r in zip(study.steps, study.runs):
                _write(out, f"compare_step_{h:g}", r)
            fig = convergence_figure(
                np.array(study.steps),
                np.array([r.figures.max_spacing_difference for r in study.runs]),
                study.observed_order,
                study.predicted_order,
                f"{scenario.name}: SUMO → analytic",
            )
            fig.savefig(out / "convergence.png", dpi=120)
        data = {"scenario": scenario.name, **draw, **study.to_json()}
        if args.json:
            print_json(data)
        else:
            print(f"scenario {scenario.name}: SUMO against the exact solution")
            print("  step (s)   max spacing diff (m)   min gap diff (m)   verdicts agree")
            for h, r in zip(study.steps, study.runs):
                f = r.figures
                print(
                    f"  {h:8g}   {f.max_spacing_difference:20.5f}   {f.min_gap_difference:16.5f}"
                    f"   {'yes' if f.verdicts_agree else 'NO'}"
                )
            print(f"  observed order {study.observed_order:.2f}, predicted {study.predicted_order:g}")
        return 0
    comparison = compare_scenario(scenario)
    if out:
        _write(out, "compare", comparison)
    if args.json:
        print_json({**draw, **comparison.to_json()})
    else:
        _print_single(comparison)
    return 0


def _print_single(c) -> None:
    a, s, f = c.analytic.outcome, c.sumo.outcome, c.figures

    def ttc(o):
        return "-" if o.ttc is None else f"{o.ttc:.4f} s"

    print(f"scenario {c.scenario.name}, SUMO step {c.scenario.time.step:g} s")
    print(f"                 {'analytic':>12s} {'SUMO':>12s}")
    print(f"  collision      {('yes' if a.collision else 'no'):>12s} {('yes' if s.collision else 'no'):>12s}")
    print(f"  TTC            {ttc(a):>12s} {ttc(s):>12s}")
    print(f"  min gap (m)    {a.min_gap:12.4f} {s.min_gap:12.4f}")
    print(
        f"  max spacing difference {f.max_spacing_difference:.5f} m at t = {f.time_of_max_difference:.3f} s"
    )
    print(f"  verdicts agree: {'yes' if f.verdicts_agree else 'NO'}")


def _print_ensemble(d: dict) -> None:
    print(f"scenario {d['scenario']}: {d['n_cases']} cases at step {d['step']:g} s, band {d['band']:g} m")
    for key, label in (
        ("all", "all cases"),
        ("outside_band", "outside the band"),
        ("near_boundary", "near boundary"),
    ):
        c = d[key]
        print(
            f"  {label:17s} n={c['total']:5d}  both={c['both_collide']:4d}  analytic only={c['analytic_only']:3d}"
            f"  SUMO only={c['sumo_only']:3d}  neither={c['neither']:5d}  agreement={c['agreement']:.4f}"
        )
    m = d["min_gap_difference"]
    print(
        f"  min gap SUMO − analytic: mean {m['mean']:.4f} m, |.| median {m['abs_p50']:.4f}, "
        f"95% {m['abs_p95']:.4f}, max {m['abs_max']:.4f} m"
    )
