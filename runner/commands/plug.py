"""``cutin-acc plug``: a user's own SUMO configuration with the external ACC on chosen vehicles."""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from runner.commands.analytic import add_params_argument, catalogue_from_args
from runner.commands.common import add_set_argument, json_ready, output_folder, print_json

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = ["add_parser", "run", "overview_figure"]

#: Scenario-file sections ``--set`` may change here.
_SECTIONS = ("controller", "sensing", "response")


def add_parser(subparsers) -> None:
    """Register ``plug``."""
    parser = subparsers.add_parser(
        "plug",
        help="run your own SUMO configuration with the external ACC driving chosen vTypes or vehicles",
        description=(
            "Start SUMOCFG headless (libsumo; --gui: sumo-gui through traci), attach the external "
            "ACC controller (sensing delay, actuation lag, response) to every vehicle of the given "
            "vTypes and to the given vehicle ids, and run until the configuration ends (or --end). "
            "Controlled vehicles get speed mode 32: SUMO never overrules the controller, and "
            "collisions are SUMO's to detect (set --collision.action in your configuration). "
            "Writes states.parquet (per recorded step and controlled vehicle: speed, acceleration, "
            "demand, sensed vehicle, spacing), collisions.csv, summary.json and overview.png into --out. "
            "Defaults: the study's example controller (ks 0.26, kv 0.71, ka -1.31, τ 1.18 s, "
            "l0 7.64 m, T_L 0.37 s), θ = 0.3 s, φ = 0, linear response. With --set "
            "sensing.anticipation=φ the intent predictor anticipates adjacent-lane vehicles whose "
            "lateral motion takes them into the follower's lane within φ."
        ),
        epilog="example: cutin-acc plug my.sumocfg --vtype acc --set sensing.delay=0.2 --out results/plug",
    )
    parser.add_argument("config", metavar="SUMOCFG", help="a SUMO configuration file")
    parser.add_argument(
        "--vtype",
        dest="vtypes",
        action="append",
        default=[],
        metavar="ID",
        help="control this vType's vehicles",
    )
    parser.add_argument(
        "--vehicle", dest="vehicles", action="append", default=[], metavar="ID", help="control this vehicle"
    )
    parser.add_argument("--out", metavar="DIR", required=True, help="folder for the results")
    add_set_argument(
        parser,
        "a controller.*, sensing.* or response.* key of the scenario file "
        "(e.g. --set sensing.delay=0.2 --set response.mode=max-braking --set controller.time_gap=1.5)",
    )
    add_params_argument(parser)
    parser.add_argument("--end", type=float, metavar="S", help="stop at this SUMO time (s)")
    parser.add_argument(
        "--sensor-range",
        type=float,
        default=200.0,
        metavar="M",
        help="look-ahead of the sensor (m, default 200)",
    )
    parser.add_argument(
        "--desired-speed",
        type=float,
        default=math.inf,
        metavar="MPS",
        help="cruise set speed (m/s); default none: without a sensed vehicle the speed is held",
    )
    parser.add_argument(
        "--record-every", type=int, default=1, metavar="K", help="record the states every K steps (default 1)"
    )
    parser.add_argument(
        "--gui", action="store_true", help="watch it in sumo-gui (through traci; needs a display)"
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(func=run)


def _settings(overrides: list[str], catalogue: bool):
    """Controller, sensing and response from the scenario-file defaults with ``--set``.

    Refused, rather than ignored: keys outside :data:`_SECTIONS`, ``controller.*``
    with a catalogue, and a prediction accuracy (the intent predictor has none).
    """
    from runner.commands.common import UserError
    from sumo_scenarios.files import load_scenario, parse_overrides

    parsed = parse_overrides(overrides)
    for key in parsed:
        section = key.split(".")[0]
        if section not in _SECTIONS:
            raise UserError(f"--set {key}: plug takes only {', '.join(s + '.*' for s in _SECTIONS)} keys")
        if section == "controller" and catalogue:
            raise UserError(f"--set {key} with --params: the catalogue gives the controller parameters")
        if key == "sensing.prediction_accuracy":
            raise UserError(
                f"--set {key}: plug anticipates with the intent predictor (sensing.anticipation is its "
                "horizon φ), which has no prediction accuracy"
            )
    base = load_scenario("table1", parsed)
    return base.controller, base.sensing, base.response


def overview_figure(states: pd.DataFrame, collisions: pd.DataFrame, title: str) -> Figure:
    """Speeds of the controlled vehicles (median and 5-95 %) and the smallest spacing against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True)
    by_time = states.groupby("time")
    speed = by_time.speed_mps.quantile([0.05, 0.5, 0.95]).unstack()
    if not speed.empty:
        axes[0].fill_between(speed.index, speed[0.05], speed[0.95], color="C0", alpha=0.25, label="5-95 %")
        axes[0].plot(speed.index, speed[0.5], color="C0", label="median")
        axes[0].legend(fontsize=8)
        spacing = by_time.spacing_m.min()
        axes[1].plot(spacing.index, spacing.to_numpy(), color="C3")
    for t in collisions.time if len(collisions) else ():
        axes[1].axvline(t, color="k", lw=0.8, ls=":")
    axes[0].set_ylabel("speed of ACC vehicles (m/s)")
    axes[1].set_ylabel("smallest spacing (m)")
    axes[1].set_xlabel("SUMO time (s)" + ("; dotted: collisions" if len(collisions) else ""))
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def run(args: argparse.Namespace) -> int:
    """Run ``plug``."""
    import matplotlib.pyplot as plt

    from acc_controller.anticipation import IntentPredictor
    from runner.commands.common import UserError
    from runner.plug import run_plugged
    from runner.session import SessionError, SumoError
    from runner.versions import software_versions

    if not args.vtypes and not args.vehicles:
        raise UserError("give --vtype ID and/or --vehicle ID: the vehicles the ACC drives")
    if not args.record_every >= 1:
        raise UserError(f"--record-every must be >= 1, got {args.record_every}")
    if args.end is not None and not args.end > 0:
        raise UserError(f"--end must be > 0 s, got {args.end}")
    out = output_folder(args.out)
    controller, sensing, response = _settings(args.overrides, catalogue=args.params is not None)
    intent = IntentPredictor(sensing.anticipation) if sensing.anticipation > 0 else None
    params = controller
    if args.params is not None:
        params = catalogue_from_args(args)

    def progress(now: float, n: int) -> None:
        if not args.json:
            print(f"\r  SUMO time {now:9.1f} s, {n} ACC vehicles", end="", file=sys.stderr, flush=True)

    try:
        result = run_plugged(
            args.config,
            vtypes=args.vtypes,
            vehicles=args.vehicles,
            params=params,
            sensing=sensing,
            response=response,
            end=args.end,
            sensor_range=args.sensor_range,
            desired_speed=args.desired_speed,
            intent=intent,
            record_every=args.record_every,
            backend="traci" if args.gui else "libsumo",
            gui=args.gui,
            progress=progress,
        )
    except (SumoError, SessionError) as exc:
        raise UserError(str(exc)) from None
    if not args.json:
        print(file=sys.stderr)
    if not result.controlled:
        print(
            "cutin-acc plug: warning: no vehicle was driven by the ACC (none of the given vTypes or "
            "vehicles was in the network before the end)",
            file=sys.stderr,
        )
    out.mkdir(parents=True, exist_ok=True)
    result.states.to_parquet(out / "states.parquet", index=False)
    result.collisions.to_csv(out / "collisions.csv", index=False)
    fig = overview_figure(result.states, result.collisions, f"{Path(args.config).name}: ACC vehicles")
    fig.savefig(out / "overview.png", dpi=120)
    plt.close(fig)
    spacing = result.states.spacing_m
    summary = {
        "config": str(Path(args.config).resolve()),
        "vtypes": args.vtypes,
        "vehicles": args.vehicles,
        "controller": "catalogue " + str(args.params) if args.params is not None else asdict(controller),
        "sensing": asdict(sensing),
        "response": asdict(response),
        "steps": result.n_steps,
        "end_time": result.end_time,
        "controlled_vehicles": len(result.controlled),
        "collisions": len(result.collisions),  # distinct (collider, victim) pairs
        "min_spacing_m": float(spacing.min()) if spacing.notna().any() else None,
        "sumo_version": result.sumo_version,
        "versions": software_versions(),
        "files": [str(out / n) for n in ("states.parquet", "collisions.csv", "overview.png", "summary.json")],
    }
    (out / "summary.json").write_text(json.dumps(json_ready(summary), indent=2) + "\n", encoding="utf-8")
    if args.json:
        print_json(summary)
    else:
        print(
            f"{result.sumo_version}: {result.n_steps} steps to t = {result.end_time:g} s, "
            f"{len(result.controlled)} vehicles driven by the ACC, {len(result.collisions)} collisions, "
            f"smallest spacing "
            + (f"{summary['min_spacing_m']:.2f} m" if summary["min_spacing_m"] is not None else "-")
        )
        print(f"written to {out}")
    return 0
