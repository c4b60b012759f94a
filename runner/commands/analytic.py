"""``cutin-acc analytic``: the exact analytic engine on one scenario or over a catalogue."""

from __future__ import annotations

import argparse

from runner.commands.common import add_scenario_arguments, print_json, scenario_from_args

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> None:
    """Register ``analytic``."""
    parser = subparsers.add_parser(
        "analytic",
        help="exact analytic solution of one cut-in (or stochastic measures over a catalogue)",
        description=(
            "Solve the follower's delay differential equation exactly (method of steps "
            "with matrix exponentials) and report collision, time to collision (TTC) and "
            "minimum gap after the cut-in. With --params, report the stochastic measures "
            "E[1/TTC], the CDF of 1/TTC and the collision probability over a catalogue."
        ),
    )
    add_scenario_arguments(parser)
    parser.add_argument(
        "--params",
        metavar="CSV",
        nargs="?",
        const="default",
        help="a parameter catalogue CSV (ks,kv,ka,lag,time_gap,standstill); "
        "'--params' alone uses the shipped default catalogue",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``analytic``."""
    from analysis.exact import evaluate
    from analysis.report_text import format_outcome, format_stochastic
    from analysis.stochastic import stochastic_measures

    from sumo_scenarios.files import load_catalogue

    scenario = scenario_from_args(args)
    if args.params is None:
        outcome = evaluate(scenario)
        if args.json:
            print_json({"scenario": scenario.name, **outcome.to_json()})
        else:
            print(format_outcome(scenario, outcome))
        return 0
    catalogue = load_catalogue(None if args.params == "default" else args.params)
    measures = stochastic_measures(scenario, catalogue)
    if args.json:
        print_json({"scenario": scenario.name, **measures.to_json()})
    else:
        print(format_stochastic(scenario, measures))
    return 0
