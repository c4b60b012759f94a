"""``cutin-acc envelope``: critical anticipation, critical delay and the safe region of a cut-in."""

from __future__ import annotations

import argparse
import json
import math
from typing import TYPE_CHECKING

from runner.commands.analytic import (
    add_params_argument,
    catalogue_from_args,
    describe_scenario,
    refuse_overrides,
)
from runner.commands.common import (
    UserError,
    add_dpi_argument,
    add_scenario_arguments,
    json_ready,
    output_folder,
    print_json,
    scenario_from_args,
)

if TYPE_CHECKING:
    from acc_controller.catalogue import ParameterCatalogue
    from sumo_scenarios.scenario import Scenario

__all__ = ["add_parser", "run", "DEFAULT_DELAYS", "NEAR_ROOT_OFFSETS"]

#: The θ grid (s) of φ_needed(θ) when ``--delays`` is not given.
DEFAULT_DELAYS = "0,0.05,0.1,0.15,0.2,0.25,0.3"
#: Offsets (s) from a critical value at which the minimum gap is reported ("near the root").
NEAR_ROOT_OFFSETS = (-0.02, -0.01, -0.005, 0.0, 0.005, 0.01, 0.02)
#: Δv_c lines (m/s) of the one-set safe boundary and Δs_c × Δv_c grid of the catalogue's levels.
BOUNDARY_SPEEDS = tuple(-10.0 + 0.5 * k for k in range(21))
LEVEL_SPACINGS = tuple(-10.0 + 1.0 * k for k in range(11))
LEVEL_SPEEDS = tuple(-10.0 + 1.0 * k for k in range(11))


def _fraction_open(text: str) -> float:
    """A number in (0, 1)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1), got {text!r}") from None
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1), got {text}")
    return value


def _list_of(text: str, what: str, low_ok) -> list[float]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise UserError(f"{what} is empty: give comma-separated values")
    values = []
    for t in items:
        try:
            v = float(t)
        except ValueError:
            raise UserError(f"{what}: {t!r} is not a number") from None
        if not low_ok(v):
            raise UserError(f"{what}: {t} is out of range")
        values.append(v)
    return values


def add_parser(subparsers) -> None:
    """Register ``envelope``."""
    parser = subparsers.add_parser(
        "envelope",
        help="critical anticipation φ*, critical delay θ* and the safe region of a cut-in",
        description=(
            "The inverse question, answered exactly: the least anticipation φ* that makes the cut-in "
            "collision-free at the scenario's delay, and the largest delay θ* it stays collision-free "
            "up to at the scenario's anticipation, by root finding on the exact minimum gap (to 1e-4 s; "
            "every sign change is reported). With --params, per set over a catalogue, and the "
            "anticipation needed for a collision probability <= --risk against θ (with prediction "
            "accuracies --accuracy). --out writes figures and CSV tables, including the safe region's "
            "boundary in the cut-in's (Δs_c, Δv_c) plane (one set) or the collision probability's "
            "level curves there (catalogue)."
        ),
        epilog="example: cutin-acc envelope aggressive --set cutin.spacing_deviation=-10 --json",
    )
    add_scenario_arguments(parser)
    add_params_argument(parser)
    parser.add_argument(
        "--risk",
        type=_fraction_open,
        default=0.01,
        metavar="EPS",
        help="with --params: the collision probability to stay at or below, in (0, 1) (default 0.01)",
    )
    parser.add_argument(
        "--delays",
        default=DEFAULT_DELAYS,
        metavar="LIST",
        help=f"with --params: the θ grid (s) of the anticipation needed (default {DEFAULT_DELAYS})",
    )
    parser.add_argument(
        "--accuracy",
        default="1,0.99,0.98",
        metavar="LIST",
        help="with --params: prediction accuracies p in (0, 1] of the anticipation needed (default 1,0.99,0.98)",
    )
    parser.add_argument(
        "--max-delay",
        type=float,
        default=None,
        metavar="S",
        help="end of the critical delay's search range (s; default 1 for one set, 0.5 with --params: "
        "past the sets' delay margins followers oscillate and stop, which the exact event solver "
        "handles one case at a time)",
    )
    parser.add_argument(
        "--allow-unstable",
        action="store_true",
        help="compute also for sets unstable at the delay asked (the values then hold on the finite "
        "horizon only)",
    )
    parser.add_argument("--out", metavar="DIR", help="folder for the figures and CSV tables")
    add_dpi_argument(parser)
    parser.set_defaults(func=run)


def _require_stable(catalogue: ParameterCatalogue, delays: list[float], allow: bool) -> None:
    """Refuse (one line) sets unstable at one of ``delays`` unless ``allow``."""
    from analysis.spectrum.stability import stability_spectral

    if allow:
        return
    for theta in sorted(set(delays)):
        result = stability_spectral(catalogue, theta)
        bad = [i for i, s in enumerate(result.stable) if not s]
        if bad:
            what = "the controller is" if len(catalogue) == 1 else f"{len(bad)} of {len(catalogue)} sets are"
            first = "" if len(catalogue) == 1 else f" (first: set {bad[0]})"
            raise UserError(
                f"{what} unstable at θ={theta:g} s{first} (rightmost root real part "
                f"{result.rightmost_real[bad[0]]:.4g} 1/s): the critical values are still defined on the "
                "finite horizon but describe a diverging follower; pass --allow-unstable to compute them"
            )


def _seconds(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def _crossings_json(crossings, i: int) -> list[dict]:
    return [{"at": at, "becomes_safe": safe} for at, safe in crossings.of(i)]


def _near(value: float, low: float, high: float) -> list[float]:
    if not math.isfinite(value):
        return []
    return sorted({min(max(value + d, low), high) for d in NEAR_ROOT_OFFSETS})


def _one_set(args: argparse.Namespace, scenario: Scenario) -> int:
    import numpy as np

    from acc_controller.catalogue import ParameterCatalogue
    from analysis.engine.anticipation_family import AnticipationFamily
    from analysis.measures.envelope import critical_anticipation, critical_delay, min_gap_at_delays
    from analysis.spectrum.stability import delay_margin

    catalogue = ParameterCatalogue.from_params(scenario.controller)
    _require_stable(catalogue, [scenario.sensing.delay], args.allow_unstable)
    phi = critical_anticipation(scenario)
    theta = critical_delay(scenario, max_delay=args.max_delay)
    margin = float(delay_margin(catalogue).margin[0])
    phi_star, theta_star = float(phi.value[0]), float(theta.value[0])
    near_phi = _near(phi_star, 0.0, phi.largest_acting)
    gaps_phi = (
        AnticipationFamily(scenario, catalogue)
        .outcomes(np.array(near_phi), np.zeros(len(near_phi), int))
        .min_gap
        if near_phi
        else np.zeros(0)
    )
    near_theta = _near(theta_star, 0.0, theta.max_delay)
    gaps_theta = min_gap_at_delays(scenario, catalogue, np.array(near_theta), np.zeros(len(near_theta), int))
    if theta.safe_to_limit[0]:
        status = f"collision-free up to the search limit θ={theta.max_delay:g} s"
    elif not theta.min_gap_at_zero[0] > 0:
        status = "collision already at θ = 0"
    else:
        status = "found"
    result = {
        "scenario": scenario.name,
        "delay": scenario.sensing.delay,
        "anticipation": scenario.sensing.anticipation,
        "critical_anticipation": _seconds(phi_star),
        "critical_delay": _seconds(theta_star),
        "min_gap_at_zero_anticipation": float(phi.min_gap_at_zero[0]),
        "largest_acting_anticipation": phi.largest_acting,
        "anticipation_crossings": _crossings_json(phi.crossings, 0),
        "critical_delay_status": status,
        "max_delay": theta.max_delay,
        "min_gap_at_zero_delay": float(theta.min_gap_at_zero[0]),
        "delay_crossings": _crossings_json(theta.crossings, 0),
        "delay_margin": margin,
        "min_gap_near_critical_anticipation": {"anticipation": near_phi, "min_gap": gaps_phi.tolist()},
        "min_gap_near_critical_delay": {"delay": near_theta, "min_gap": gaps_theta.tolist()},
    }
    files = _write_one_set(args, scenario, result) if args.out else []
    if files:
        result["files"] = files
    if args.json:
        print_json(result)
        return 0
    print(describe_scenario(scenario))
    print(_format_one(result))
    return 0


def _fmt(x: float | None) -> str:
    return "none" if x is None else f"{x:.4f} s"


def _format_one(r: dict) -> str:
    phi, theta = r["critical_anticipation"], r["critical_delay"]
    if phi is None:
        phi_line = f"none up to the largest acting φ = {r['largest_acting_anticipation']:g} s"
    elif phi == 0:
        phi_line = "0 s (collision-free without anticipation)"
    else:
        phi_line = _fmt(phi)
    theta_line = _fmt(theta) if theta is not None else f"none ({r['critical_delay_status']})"
    lines = [
        f"critical anticipation φ*   {phi_line}  [min gap at φ = 0: {r['min_gap_at_zero_anticipation']:.4f} m]",
        f"critical delay θ*          {theta_line}  [delay margin {r['delay_margin']:.4f} s]",
    ]
    for key, name in (("anticipation_crossings", "φ"), ("delay_crossings", "θ")):
        items = r[key]
        text = ", ".join(
            f"{c['at']:.4f} s ({'becomes safe' if c['becomes_safe'] else 'becomes unsafe'})" for c in items
        )
        lines.append(f"sign changes in {name}:{' ' * (10 - len(name))}{text or 'none'}")
    for key, name in (
        ("min_gap_near_critical_anticipation", "anticipation"),
        ("min_gap_near_critical_delay", "delay"),
    ):
        table = r[key]
        if table[name]:
            lines.append(
                f"min gap near the critical {name}:  "
                + "  ".join(f"{x:.4f} s: {g:+.4f} m" for x, g in zip(table[name], table["min_gap"]))
            )
    if theta is not None and theta > r["delay_margin"]:
        lines.append(
            "note: θ* exceeds the delay margin: collision-free on the horizon, but the follower is unstable there"
        )
    return "\n".join(lines)


def _write_one_set(args: argparse.Namespace, scenario: Scenario, result: dict) -> list[str]:
    import pandas as pd

    from analysis.figures.envelope import boundary_figure
    from analysis.measures.envelope import safe_boundary

    out = output_folder(args.out)
    boundary = safe_boundary(scenario, BOUNDARY_SPEEDS)
    out.mkdir(parents=True, exist_ok=True)
    pts = boundary.points()
    pd.DataFrame(
        {
            "cutin_speed_difference_mps": pts[:, 1],
            "cutin_spacing_deviation_m": pts[:, 0],
            "becomes_safe": pts[:, 2].astype(bool),
        }
    ).to_csv(out / "safe_boundary.csv", index=False)
    point = (scenario.cutin.spacing_deviation, scenario.cutin.speed_difference)
    title = f"{scenario.name}: θ = {scenario.sensing.delay:g} s, φ = {scenario.sensing.anticipation:g} s, {scenario.response.mode}"
    boundary_figure(boundary, point, title).savefig(out / "safe_region.png", dpi=args.dpi)
    (out / "envelope.json").write_text(json.dumps(json_ready(result), indent=2) + "\n", encoding="utf-8")
    return ["safe_boundary.csv", "safe_region.png", "envelope.json"]


def _catalogue(args: argparse.Namespace, scenario: Scenario) -> int:
    import numpy as np
    import pandas as pd

    from analysis.measures.envelope import (
        STUDY_POINTS,
        anticipation_needed,
        critical_anticipation,
        critical_delay,
    )
    from analysis.spectrum.stability import delay_margin

    refuse_overrides(args, ("controller",), "with --params the catalogue gives the controller parameters")
    delays = _list_of(args.delays, "--delays (the θ grid)", lambda v: v >= 0)
    accuracies = _list_of(args.accuracy, "--accuracy", lambda v: 0 < v <= 1)
    catalogue = catalogue_from_args(args)
    _require_stable(catalogue, [scenario.sensing.delay, *delays], args.allow_unstable)
    phi = critical_anticipation(scenario, catalogue)
    theta = critical_delay(scenario, catalogue, max_delay=args.max_delay)
    needed = anticipation_needed(
        scenario, catalogue, delays, risk=args.risk, prediction_accuracies=accuracies
    )
    margin = delay_margin(catalogue).margin
    n = len(catalogue)
    per_set = pd.DataFrame(
        {
            "set": np.arange(n),
            "critical_anticipation_s": phi.value,
            "min_gap_at_zero_anticipation_m": phi.min_gap_at_zero,
            "anticipation_crossings": np.bincount(phi.crossings.owner, minlength=n),
            "critical_delay_s": theta.value,
            "min_gap_at_zero_delay_m": theta.min_gap_at_zero,
            "collision_free_to_max_delay": theta.safe_to_limit,
            "delay_crossings": np.bincount(theta.crossings.owner, minlength=n),
            "delay_margin_s": margin,
        }
    )
    rows = []
    for i, p in enumerate(needed.prediction_accuracies):
        for j, d in enumerate(needed.delays):
            rows.append(
                {
                    "delay_s": float(d),
                    "prediction_accuracy": float(p),
                    "anticipation_needed_s": float(needed.needed[i, j]),
                    "collision_probability_at_needed": float(needed.probability_at_needed[i, j]),
                    "collision_probability_without_anticipation": float(needed.probability_without[j]),
                    "collision_probability_at_largest_anticipation": float(needed.probability_at_largest[j]),
                    "largest_acting_anticipation_s": needed.per_delay[j].largest_acting,
                }
            )
    table = pd.DataFrame(rows)
    result = {
        "scenario": scenario.name,
        "n_sets": n,
        "delay": scenario.sensing.delay,
        "anticipation": scenario.sensing.anticipation,
        "risk": args.risk,
        "critical_anticipation": [_seconds(v) for v in phi.value],
        "critical_delay": [_seconds(v) for v in theta.value],
        "min_gap_at_zero_anticipation": phi.min_gap_at_zero.tolist(),
        "sets_with_several_anticipation_crossings": int((per_set.anticipation_crossings > 1).sum()),
        "sets_with_several_delay_crossings": int((per_set.delay_crossings > 1).sum()),
        "anticipation_needed": [
            {
                "prediction_accuracy": float(p),
                "delays": needed.delays.tolist(),
                "anticipation_needed": [_seconds(v) for v in needed.needed[i]],
                "collision_probability_at_needed": [_seconds(v) for v in needed.probability_at_needed[i]],
            }
            for i, p in enumerate(needed.prediction_accuracies)
        ],
        "collision_probability_without_anticipation": needed.probability_without.tolist(),
        "collision_probability_at_largest_anticipation": needed.probability_at_largest.tolist(),
        "largest_acting_anticipation": [r.largest_acting for r in needed.per_delay],
        "study_points": [{"delay": d, "anticipation": a} for d, a in STUDY_POINTS],
    }
    if args.out:
        result["files"] = _write_catalogue(args, scenario, catalogue, per_set, table, needed, result)
    if args.json:
        print_json(result)
        return 0
    print(describe_scenario(scenario))
    print(_format_catalogue(result, per_set, table, theta.max_delay))
    return 0


def _format_catalogue(result: dict, per_set, table, max_delay: float) -> str:
    import numpy as np

    n = result["n_sets"]
    phi = per_set.critical_anticipation_s.to_numpy()
    theta = per_set.critical_delay_s.to_numpy()

    def summary(values: np.ndarray) -> str:
        ok = values[np.isfinite(values)]
        if ok.size == 0:
            return "none found"
        q = np.quantile(ok, [0.0, 0.5, 0.9, 1.0])
        return f"min {q[0]:.4f}  median {q[1]:.4f}  90 % {q[2]:.4f}  max {q[3]:.4f} s"

    lines = [
        f"parameter sets                  {n}",
        f"critical anticipation φ*        {summary(phi)}",
        f"  0 (safe without anticipation) {int((phi == 0).sum())}",
        f"  none up to θ - t_start        {int(np.isnan(phi).sum())}",
        f"  several sign changes          {result['sets_with_several_anticipation_crossings']}",
        f"critical delay θ*               {summary(theta)}",
        f"  collision already at θ = 0    {int((~(per_set.min_gap_at_zero_delay_m > 0)).sum())}",
        f"  collision-free to {max_delay:g} s        {int(per_set.collision_free_to_max_delay.sum())}",
        f"  several sign changes          {result['sets_with_several_delay_crossings']}",
        f"anticipation needed for P(collision) <= {result['risk']:g} (s):",
    ]
    accuracies = sorted(table.prediction_accuracy.unique(), reverse=True)
    lines.append(
        "   θ (s)  " + "".join(f"{f'p={p:g}':>10}" for p in accuracies) + "   P(φ=0)  P(φ=θ-t_start)"
    )
    for d in sorted(table.delay_s.unique()):
        sub = table[table.delay_s == d]
        cells = []
        for p in accuracies:
            v = float(sub[sub.prediction_accuracy == p].anticipation_needed_s.iloc[0])
            cells.append(f"{'none' if not math.isfinite(v) else f'{v:.4f}':>10}")
        p0 = float(sub.collision_probability_without_anticipation.iloc[0])
        p_top = float(sub.collision_probability_at_largest_anticipation.iloc[0])
        lines.append(f"  {d:6.3f}  " + "".join(cells) + f"   {p0:.4f}  {p_top:.4f}")
    lines.append(
        "study: "
        + ", ".join(f"θ={d['delay']:g} s -> φ={d['anticipation']:g} s" for d in result["study_points"])
    )
    return "\n".join(lines)


def _write_catalogue(args, scenario, catalogue, per_set, table, needed, result) -> list[str]:
    import pandas as pd

    from analysis.figures.envelope import levels_figure, needed_figure
    from analysis.measures.envelope import collision_probability_levels

    out = output_folder(args.out)
    levels = collision_probability_levels(scenario, catalogue, LEVEL_SPACINGS, LEVEL_SPEEDS)
    out.mkdir(parents=True, exist_ok=True)
    per_set.to_csv(out / "per_set.csv", index=False)
    table.to_csv(out / "anticipation_needed.csv", index=False)
    rows = [
        {"level": level, "curve": k, "cutin_spacing_deviation_m": x, "cutin_speed_difference_mps": y}
        for level, lines in levels.curves.items()
        for k, line in enumerate(lines)
        for x, y in line
    ]
    pd.DataFrame(
        rows, columns=["level", "curve", "cutin_spacing_deviation_m", "cutin_speed_difference_mps"]
    ).to_csv(out / "collision_levels.csv", index=False)
    what = f"{scenario.name}, {scenario.response.mode}, {len(catalogue)} sets"
    needed_figure(needed, what).savefig(out / "anticipation_needed.png", dpi=args.dpi)
    point = (scenario.cutin.spacing_deviation, scenario.cutin.speed_difference)
    title = f"{what}: θ = {scenario.sensing.delay:g} s, φ = {scenario.sensing.anticipation:g} s"
    levels_figure(levels, point, title).savefig(out / "collision_levels.png", dpi=args.dpi)
    (out / "envelope.json").write_text(json.dumps(json_ready(result), indent=2) + "\n", encoding="utf-8")
    return [
        "per_set.csv",
        "anticipation_needed.csv",
        "collision_levels.csv",
        "anticipation_needed.png",
        "collision_levels.png",
        "envelope.json",
    ]


def run(args: argparse.Namespace) -> int:
    """Run ``envelope``."""
    if args.max_delay is None:
        args.max_delay = 1.0 if args.params is None else 0.5
    if not args.max_delay > 0:
        raise UserError(f"--max-delay must be > 0 s, got {args.max_delay!r}")
    if args.out:
        output_folder(args.out)  # refuse a file before computing
    scenario = scenario_from_args(args)
    if args.params is None:
        return _one_set(args, scenario)
    return _catalogue(args, scenario)
