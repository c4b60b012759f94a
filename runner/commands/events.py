"""``cutin-acc events``: the cut-in events of plug results folders and how well the engines predict them."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from runner.commands.analytic import add_params_argument
from runner.commands.common import UserError, add_dpi_argument, output_folder, print_json

__all__ = ["add_parser", "run", "format_summary"]


def add_parser(subparsers) -> None:
    """Register ``events``."""
    parser = subparsers.add_parser(
        "events",
        help="cut-in events of plug results folders, replayed and predicted by the study's SSM",
        description=(
            "Extract the cut-in events from one or more `cutin-acc plug` results folders (a controlled "
            "vehicle's sensed vehicle changes to a closer one while it keeps its lane), with the study's "
            "initial states 1 s before, the observed outcome and flags for what breaks the study's "
            "assumptions; replay each event with the exact model driven by the observed trajectories (a) "
            "and predict it from its initial state with the study's assumed manoeuvre (b), for the "
            "follower's parameter set and over a catalogue. Several folders are pooled into one "
            "validation. Writes events.parquet, validation.json and figures (into the folder, or --out)."
        ),
        epilog="example: cutin-acc plug ramp.sumocfg --penetration 0.3 --out r -- --step-length 0.1 && cutin-acc events r",
    )
    parser.add_argument("folders", metavar="DIR", nargs="+", help="plug results folders")
    parser.add_argument(
        "--out", metavar="FOLDER", help="where to write (default: the folder; required for several)"
    )
    parser.add_argument(
        "--assume",
        choices=("dip", "max-braking"),
        default="dip",
        help="prediction (b): the cut-in vehicle's velocity dip with the run's response (default), or with "
        "the follower braking at u_b from its switch",
    )
    parser.add_argument(
        "--max-braking", type=float, metavar="U_B", help="u_b (m/s²) for --assume max-braking"
    )
    add_params_argument(parser)
    parser.add_argument(
        "--n-sets",
        type=int,
        default=20,
        metavar="N",
        help="catalogue sets of the stochastic SSM: a seeded sample of N (default 20; 0: all)",
    )
    parser.add_argument(
        "--sample-seed", type=int, default=0, metavar="S", help="seed of that sample (default 0)"
    )
    parser.add_argument(
        "--horizon", type=float, default=5.0, metavar="S", help="window after the cut-in (s, default 5)"
    )
    parser.add_argument("--before", type=float, default=1.0, metavar="S", help="t0 - t^l (s, default 1)")
    add_dpi_argument(parser)
    parser.add_argument("--json", action="store_true", help="print validation.json")
    parser.set_defaults(func=run)


def format_summary(validation: dict) -> str:
    """The validation in a few lines.

    Examples
    --------
    >>> from runner.commands.events import format_summary
    >>> print(format_summary({"counts": {"events": 3, "clean": 1, "flags": {"road": 2}}}))
    events 3, clean 1; flagged: road 2
    """
    c = validation["counts"]
    flags = ", ".join(f"{k} {v}" for k, v in c["flags"].items() if v)
    lines = [f"events {c['events']}, clean {c['clean']}" + (f"; flagged: {flags}" if flags else "")]
    replay = validation.get("replay")
    if replay:
        for name in ("clean", "modelled", "all"):
            if name not in replay:
                continue
            e = replay[name]["min_gap_error_m"]
            if e["n"]:
                lines.append(
                    f"replay (a), {name}: |min gap error| median {e['median']:.3f} m, 95 % {e['p95']:.3f} m, "
                    f"max {e['max']:.3f} m; within 0.3 m {100 * e['share_within_0.3_m']:.1f} % of {e['n']}"
                )
    pred = validation.get("predictive", {}).get("all")
    if pred:
        own = pred["own_set_collision_vs_conflict"]
        lines.append(
            f"prediction (b): {pred['events']} events, {pred['observed_conflicts']} observed conflicts "
            f"(min TTC < {pred['conflict_ttc_s']} s or collision), {pred['observed_collisions']} collisions"
        )
        lines.append(
            f"  follower's set, predicted collision: precision {_pct(own['precision'])}, recall {_pct(own['recall'])}"
        )
        if "roc_auc_probability_vs_conflict" in pred:
            cat = pred["catalogue_vs_conflict"]
            lines.append(
                f"  catalogue P(collision) >= {pred['threshold_probability']}: precision {_pct(cat['precision'])}, "
                f"recall {_pct(cat['recall'])}; ROC AUC {_num(pred['roc_auc_probability_vs_conflict'])}; "
                f"Spearman E[1/t*] vs 1/min TTC "
                f"{_num(pred['spearman_mean_inverse_ttc_vs_observed_inverse_min_ttc'])}"
            )
    ssm = validation.get("sumo_ssm", {}).get("all")
    if ssm:
        below = ssm["ttc_below_threshold_vs_conflict"]
        lines.append(
            f"SUMO's SSM device: TTC logged for {ssm['logged']} of {ssm['events']} events; TTC < 1.5 s: "
            f"precision {_pct(below['precision'])}, recall {_pct(below['recall'])}; ROC AUC 1/TTC "
            f"{_num(ssm['roc_auc_inverse_ttc_vs_conflict'])}, DRAC {_num(ssm['roc_auc_drac_vs_conflict'])}"
        )
    dist = validation.get("distributions", {})
    if dist.get("accepted_gap_m"):
        lines.append(
            f"accepted gap median {dist['accepted_gap_m']['0.5']:.1f} m "
            f"(Waymo Open Motion highway cut-ins: 9.57 m); relative speed median "
            f"{dist['relative_speed_mps']['0.5']:.2f} m/s"
        )
    return "\n".join(lines)


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _num(x) -> str:
    return "-" if x is None else f"{x:.3f}"


def run(args: argparse.Namespace) -> int:
    """Run ``events``."""
    from acc_controller.validation import ParameterError
    from runner.commands.analytic import catalogue_from_args
    from runner.sumo.events import EventSettings, analyse_folder, pool_analyses, write_analysis

    if len(args.folders) > 1 and not args.out:
        raise UserError("several folders are pooled: give --out FOLDER for the pooled results")
    for name, value in (("--horizon", args.horizon), ("--before", args.before)):
        if not value > 0:
            raise UserError(f"{name} must be > 0 s, got {value}")
    if args.n_sets < 0:
        raise UserError(f"--n-sets must be >= 0, got {args.n_sets}")
    if args.max_braking is not None and args.assume != "max-braking":
        raise UserError("--max-braking is the braking bound of --assume max-braking")
    out = output_folder(args.out or args.folders[0])
    for folder in args.folders:
        path = Path(folder)
        if not (path / "states.parquet").is_file() or not (path / "summary.json").is_file():
            raise UserError(f"{folder} is not a plug results folder (no states.parquet or summary.json)")
    try:
        settings = EventSettings(
            before=args.before,
            horizon=args.horizon,
            assume=args.assume,
            max_braking=args.max_braking,
            n_sets=args.n_sets,
            sample_seed=args.sample_seed,
        )
    except ParameterError as exc:
        raise UserError(str(exc)) from None
    catalogue = catalogue_from_args(args)
    analyses = [analyse_folder(f, settings=settings, catalogue=catalogue) for f in args.folders]
    if len(analyses) == 1:
        analysis = analyses[0]
    else:
        analysis = pool_analyses(analyses, [str(f) for f in args.folders])
    write_analysis(analysis, out, dpi=args.dpi)
    if args.json:
        print_json(analysis.validation)
    else:
        print(format_summary(analysis.validation))
        print(f"written to {out}", file=sys.stderr)
    return 0
