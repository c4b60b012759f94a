"""``cutin-acc analytic``: the exact analytic engine on one scenario or over a catalogue."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from runner.commands.common import add_scenario_arguments, print_json, scenario_from_args

if TYPE_CHECKING:
    from acc_controller.catalogue import ParameterCatalogue
    from analysis.engine.outcome import CutInOutcome
    from analysis.measures.stochastic import StochasticMeasures
    from sumo_scenarios.scenario import Scenario

__all__ = [
    "add_parser",
    "run",
    "add_params_argument",
    "add_seed_argument",
    "catalogue_from_args",
    "refuse_overrides",
    "resolved_prediction",
    "describe_prediction",
    "format_outcome",
    "describe_scenario",
]


def add_params_argument(parser: argparse.ArgumentParser) -> None:
    """``--params [CSV]``: a parameter catalogue (the shipped one when no file is given)."""
    parser.add_argument(
        "--params",
        metavar="CSV",
        nargs="?",
        const="default",
        help="a parameter catalogue CSV with header ks,kv,ka,lag,time_gap,standstill; "
        "'--params' alone uses the shipped default catalogue (334 sets)",
    )


def _seed(text: str) -> int:
    """``--seed``: an integer >= 0."""
    try:
        seed = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if seed < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {seed}")
    return seed


_SEED_HELP = (
    "with sensing.prediction_accuracy p < 1: seed of the draw that decides whether the run's "
    "cut-in is predicted, the same draw in `run`, `analytic` and `compare` (default 0)"
)


def add_seed_argument(parser: argparse.ArgumentParser, help: str = _SEED_HELP) -> None:
    """``--seed``: an integer >= 0 (by default the draw that decides whether a single run's cut-in is
    predicted, p < 1; ``help`` says what else it seeds)."""
    parser.add_argument("--seed", type=_seed, default=0, metavar="N", help=help)


def resolved_prediction(scenario: Scenario, seed: int) -> tuple[Scenario, bool | None]:
    """The scenario with its prediction drawn when p < 1, and whether it was predicted (None: p = 1)."""
    if scenario.sensing.prediction_accuracy == 1.0:
        return scenario, None
    return scenario.resolve_prediction(seed)


def describe_prediction(scenario: Scenario, seed: int, predicted: bool) -> str:
    """How the prediction draw of a single run went, in one line."""
    how = "predicted: φ applies" if predicted else "missed: no anticipation (φ = 0)"
    return f"prediction accuracy p={scenario.sensing.prediction_accuracy:g}, seed {seed}: cut-in {how}"


def refuse_overrides(args: argparse.Namespace, prefixes: tuple[str, ...], why: str) -> None:
    """Refuse, rather than ignore, ``--set`` keys equal to or under one of ``prefixes``."""
    from runner.commands.common import UserError
    from sumo_scenarios.files import parse_overrides

    for key in parse_overrides(args.overrides):
        if any(key == p or key.startswith(p + ".") for p in prefixes):
            raise UserError(f"--set {key}: {why}")


def catalogue_from_args(args: argparse.Namespace) -> ParameterCatalogue:
    """The catalogue ``--params`` names: the shipped one for ``--params`` alone (or when absent)."""
    from sumo_scenarios.files import load_catalogue

    return load_catalogue(None if args.params in (None, "default") else args.params)


def add_parser(subparsers) -> None:
    """Register ``analytic``."""
    parser = subparsers.add_parser(
        "analytic",
        help="exact analytic solution of one cut-in (or stochastic measures over a catalogue)",
        description=(
            "Solve the ACC follower's delay differential equation exactly (method of steps with "
            "matrix exponentials) and report collision, time to collision (TTC, s after the cut-in) "
            "and the minimum gap after the cut-in. With --params, report the stochastic measures "
            "over a parameter catalogue: collision probability, E[1/TTC] and the CDF of 1/TTC."
        ),
        epilog="example: cutin-acc analytic aggressive --set sensing.anticipation=0.6 --json",
    )
    add_scenario_arguments(parser)
    add_params_argument(parser)
    add_seed_argument(parser)
    parser.set_defaults(func=run)


def describe_scenario(s: Scenario) -> str:
    """A one-paragraph description of the case."""
    return (
        f"scenario {s.name}: follower {s.follower_speed:g} m/s; cut-in Δs={s.cutin.spacing_deviation:g} m, "
        f"Δv={s.cutin.speed_difference:g} m/s; leader Δs={s.leader.spacing_deviation:g} m, "
        f"Δv={s.leader.speed_difference:g} m/s\n"
        f"sensing delay θ={s.sensing.delay:g} s, anticipation φ={s.sensing.anticipation:g} s, "
        f"response {s.response.mode}"
        + (f" (u_b={s.response.max_braking:g} m/s²)" if s.response.mode == "max-braking" else "")
        + (
            f"\nthe anticipation acts as φ={s.effective_anticipation:g} s: the run starts at "
            f"t={s.time.start:g} s and a switch before the start acts at the start"
            if s.effective_anticipation < s.sensing.anticipation
            else ""
        )
    )


def format_outcome(s: Scenario, outcome: CutInOutcome) -> str:
    """The outcome as readable lines."""
    ttc = "none" if outcome.ttc is None else f"{outcome.ttc:.4f} s after the cut-in"
    return "\n".join(
        [
            describe_scenario(s),
            f"engine      {outcome.engine}",
            f"collision   {'yes' if outcome.collision else 'no'}",
            f"TTC         {ttc}",
            f"min gap     {outcome.min_gap:.4f} m at t = {outcome.t_min_gap:.4f} s",
        ]
    )


def format_stochastic(s: Scenario, m: StochasticMeasures) -> str:
    """The catalogue measures as readable lines."""
    data = m.to_json()
    lines = [
        describe_scenario(s),
        f"parameter sets            {m.n_sets}",
        f"prediction accuracy p     {m.prediction_accuracy:g}",
        f"collision probability     {m.collision_probability:.4f}",
        f"  with anticipation       {data['collision_probability_anticipated']:.4f}",
        f"  without anticipation    {data['collision_probability_unanticipated']:.4f}",
        f"E[1/TTC]                  {m.mean_inverse_ttc:.4f} 1/s",
        "CDF of 1/TTC:  gamma (1/s)   C(gamma)",
    ]
    for g, c in zip(data["cdf"]["gamma"][::4], data["cdf"]["value"][::4]):
        lines.append(f"               {g:10.4f}   {c:.4f}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run ``analytic``."""
    # The engines are imported here, not with the module: ``cutin-acc --help`` and the
    # worker processes of ``cutin-acc batch`` (which import the command line) start fast.
    from analysis.engine.exact import evaluate
    from analysis.measures.stochastic import stochastic_measures

    scenario = scenario_from_args(args)
    if args.params is None:
        resolved, predicted = resolved_prediction(scenario, args.seed)
        outcome = evaluate(resolved)
        draw = {} if predicted is None else {"seed": args.seed, "predicted": predicted}
        if args.json:
            print_json({"scenario": scenario.name, **draw, **outcome.to_json()})
        else:
            if predicted is not None:
                print(describe_prediction(scenario, args.seed, predicted))
            print(format_outcome(scenario, outcome))
        return 0
    refuse_overrides(args, ("controller",), "with --params the catalogue gives the controller parameters")
    catalogue = catalogue_from_args(args)
    measures = stochastic_measures(scenario, catalogue)
    if args.json:
        print_json({"scenario": scenario.name, **measures.to_json()})
    else:
        print(format_stochastic(scenario, measures))
    return 0
