"""``cutin-acc plug``: a user's own SUMO configuration with the external ACC on chosen vehicles."""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from runner.commands.analytic import add_params_argument, add_seed_argument, catalogue_from_args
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
        help="run your own SUMO configuration with the external ACC driving a share of its vehicles",
        description=(
            "Start SUMOCFG headless (libsumo; --gui: sumo-gui through traci), attach the external "
            "ACC controller (sensing delay, actuation lag, response) to a seeded share --penetration "
            "of the vehicles of the given vTypes (default: every passenger-class vehicle) and to the "
            "given vehicle ids, and run until the configuration ends (or --end). "
            "Profile 'network' (default): an ACC as on the road, with a set speed (the lane's limit "
            "x the vehicle's speedFactor, or --set-speed), speed control and the study's gap law "
            "(the smaller demand wins), collision avoidance, demand bounds (--min-accel, --max-accel; "
            "ISO 15622: -3.5 / +2.0 m/s²), take-over braking beyond them where the collision "
            "avoidance needs more (counted; --no-takeover: never) and hand-over zones before junctions without priority, "
            "traffic lights, lane ends the route must leave and lower speed limits, where SUMO's safe "
            "speed may lower the command (each such vehicle-step is counted). Profile 'study': the "
            "study's unbounded law, speed mode 32 everywhere (SUMO never overrules it). "
            "Collisions are SUMO's to detect (physical overlap unless your configuration says "
            "otherwise). Options after -- go to SUMO (e.g. -- --step-length 0.1). "
            "Writes states.parquet, collisions.csv (with the controlled vehicle's role), summary.json "
            "(arrivals, teleports, emergency stops, travel times, who set the speed) and overview.png. "
            "Defaults: the study's example controller (ks 0.26, kv 0.71, ka -1.31, τ 1.18 s, "
            "l0 7.64 m, T_L 0.37 s), θ = 0.3 s, φ = 0, linear response. With --set "
            "sensing.anticipation=φ the intent predictor anticipates adjacent-lane vehicles whose "
            "lateral motion takes them into the follower's lane within φ."
        ),
        epilog=(
            "example: cutin-acc plug my.sumocfg --penetration 0.3 --seed 1 --set sensing.delay=0.3 "
            "--out results/plug -- --step-length 0.1"
        ),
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
        "--penetration",
        type=float,
        default=1.0,
        metavar="P",
        help="share in [0, 1] of the --vtype (default: passenger-class) vehicles the ACC drives (default 1)",
    )
    add_seed_argument(parser, "seed of the penetration draw and the catalogue sets per vehicle (default 0)")
    parser.add_argument(
        "--profile",
        choices=("network", "study"),
        default="network",
        help="network: the ACC as on a road (default); study: the study's unbounded law, no road rules",
    )
    parser.add_argument(
        "--set-speed",
        type=float,
        metavar="MPS",
        help="network profile: cruise set speed (m/s), capped by the allowed speed; default the allowed "
        "speed (lane limit x speedFactor, vType maxSpeed)",
    )
    parser.add_argument(
        "--min-accel",
        type=float,
        default=-3.5,
        metavar="A",
        help="network profile: lower demand bound (m/s², default -3.5)",
    )
    parser.add_argument(
        "--max-accel",
        type=float,
        default=2.0,
        metavar="A",
        help="network profile: upper demand bound (m/s², default 2.0)",
    )
    parser.add_argument(
        "--jerk-limit",
        type=float,
        default=math.inf,
        metavar="J",
        help="network profile: demand jerk limit (m/s³)",
    )
    parser.add_argument(
        "--no-takeover",
        dest="takeover",
        action="store_false",
        help="network profile: never brake beyond --min-accel (default: where the collision avoidance "
        "needs more, the vehicle brakes as it needs, up to its emergencyDecel, counted as take-over)",
    )
    parser.add_argument(
        "--takeover-decel",
        type=float,
        metavar="D",
        help="network profile: strongest take-over deceleration (m/s², > 0; default the vType's emergencyDecel)",
    )
    parser.add_argument(
        "--no-pull-out",
        dest="pull_out",
        action="store_false",
        help="network profile: the ACC starts itself from a yield line (default: a vehicle halted at the "
        "stop line of a junction without priority is driven by SUMO's own driver until it is across, "
        "counted as set by the road, kind pull_out)",
    )
    parser.add_argument(
        "--baseline",
        action="store_true",
        help="also run the configuration with SUMO alone and with SUMO's own ACC model on the same "
        "vehicles (carFollowModel ACC, tau = the time gap) and print the three rows",
    )
    parser.add_argument(
        "--desired-speed",
        type=float,
        default=math.inf,
        metavar="MPS",
        help="study profile: cruise set speed (m/s); default none: without a sensed vehicle the speed is held",
    )
    parser.add_argument(
        "--record-every", type=int, default=1, metavar="K", help="record the states every K steps (default 1)"
    )
    parser.add_argument(
        "--gui", action="store_true", help="watch it in sumo-gui (through traci; needs a display)"
    )
    parser.add_argument(
        "--events",
        action="store_true",
        help="also record the adjacent-lane leaders (neighbours.parquet) and extract the cut-in events, "
        "replay and predict them (as cutin-acc events DIR afterwards)",
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(func=run, sumo_args=[])


def _profile(args: argparse.Namespace):
    """The network profile from the options (None for --profile study)."""
    from acc_controller.network_profile import NetworkProfile
    from acc_controller.validation import ParameterError
    from runner.commands.common import UserError

    if args.profile == "study":
        for flag, value, default in (
            ("--set-speed", args.set_speed, None),
            ("--min-accel", args.min_accel, -3.5),
            ("--max-accel", args.max_accel, 2.0),
            ("--jerk-limit", args.jerk_limit, math.inf),
            ("--no-takeover", args.takeover, True),
            ("--takeover-decel", args.takeover_decel, None),
            ("--no-pull-out", args.pull_out, True),
        ):
            if value != default:
                raise UserError(f"{flag} belongs to the network profile; --profile study has no bounds")
        return None
    if not math.isinf(args.desired_speed):
        raise UserError("--desired-speed is the study profile's; with the network profile use --set-speed")
    try:
        return NetworkProfile(
            set_speed=args.set_speed,
            max_accel=args.max_accel,
            min_accel=args.min_accel,
            jerk_limit=args.jerk_limit,
            takeover=args.takeover,
            takeover_decel=args.takeover_decel,
            pull_out=args.pull_out,
        )
    except ParameterError as exc:
        raise UserError(str(exc)) from None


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
    from acc_controller.validation import ParameterError
    from runner.commands.common import UserError
    from runner.sumo.plug import run_plugged
    from runner.sumo.plugin import PluginError
    from runner.sumo.session import SessionError, SumoError
    from runner.sumo.versions import software_versions

    if not 0.0 <= args.penetration <= 1.0:
        raise UserError(f"--penetration must be a share in [0, 1], got {args.penetration}")
    if not args.record_every >= 1:
        raise UserError(f"--record-every must be >= 1, got {args.record_every}")
    if args.end is not None and not args.end > 0:
        raise UserError(f"--end must be > 0 s, got {args.end}")
    profile = _profile(args)
    vclasses = () if args.vtypes or args.vehicles else ("passenger",)
    _check_config(args.config, args.vtypes, args.sumo_args)
    out = output_folder(args.out)
    controller, sensing, response = _settings(args.overrides, catalogue=args.params is not None)
    intent = IntentPredictor(sensing.anticipation) if sensing.anticipation > 0 else None
    params = controller
    if args.params is not None:
        params = catalogue_from_args(args)

    def progress(now: float, n: int) -> None:
        if not args.json:
            print(f"\r  SUMO time {now:9.1f} s, {n} ACC vehicles", end="", file=sys.stderr, flush=True)

    common = dict(
        end=args.end,
        backend="traci" if args.gui else "libsumo",
        gui=args.gui,
        sumo_args=[*_COLLISION_DEFAULTS, *args.sumo_args],
        progress=progress,
    )
    fleet = dict(
        vtypes=args.vtypes,
        vehicles=args.vehicles,
        vclasses=vclasses,
        penetration=args.penetration,
        seed=args.seed,
        params=params,
        sensing=sensing,
        response=response,
    )
    try:
        result = run_plugged(
            args.config,
            profile=profile,
            sensor_range=args.sensor_range,
            desired_speed=args.desired_speed,
            intent=intent,
            record_every=args.record_every,
            record_neighbours=args.events,
            **fleet,
            **common,
        )
        _require_controlled(result, args)
        alone = native = None
        if args.baseline:
            alone = run_plugged(args.config, **{**fleet, "vtypes": (), "vehicles": (), "vclasses": ()},
                                driver="sumo", **common)  # fmt: skip
            native = run_plugged(args.config, driver="sumo-acc", **fleet, **common)
    except (SumoError, SessionError) as exc:
        raise UserError(str(exc)) from None
    except PluginError as exc:
        raise UserError(str(exc)) from None
    except ParameterError as exc:
        if "at least one step" in str(exc):
            raise UserError(f"{exc} (give SUMO a finer step after --, e.g. -- --step-length 0.1)") from None
        raise
    if not args.json:
        print(file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    result.states.to_parquet(out / "states.parquet", index=False)
    result.collisions.to_csv(out / "collisions.csv", index=False)
    if result.neighbours is not None:
        result.neighbours.to_parquet(out / "neighbours.parquet", index=False)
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
        "profile": args.profile,
        "network_profile": asdict(profile) if profile is not None else None,
        "penetration": args.penetration,
        "seed": args.seed,
        "vclasses": list(vclasses),
        "sumo_args": args.sumo_args,
        "controlled_vehicles": len(result.controlled),
        "wall_time_s": result.wall_time_s,
        "sumo_step_time_s": result.sumo_step_time_s,
        "collisions": len(result.collisions),  # distinct (collider, victim) pairs
        "collisions_by_role": result.collisions.acc_role.value_counts().to_dict()
        if len(result.collisions)
        else {},
        **result.traffic,
        "sumo_alone": _alone_summary(alone) if alone is not None else None,
        "sumo_acc": _alone_summary(native) if native is not None else None,
        "min_spacing_m": float(spacing.min()) if spacing.notna().any() else None,
        "sumo_version": result.sumo_version,
        "versions": software_versions(),
        "files": [str(out / n) for n in ("states.parquet", "collisions.csv", "overview.png", "summary.json")],
    }
    (out / "summary.json").write_text(json.dumps(json_ready(summary), indent=2) + "\n", encoding="utf-8")
    if args.events:
        from runner.sumo.events import analyse_folder, write_analysis

        write_analysis(analyse_folder(out), out)
    if args.json:
        print_json(summary)
    else:
        print(
            f"{result.sumo_version}: {result.n_steps} steps to t = {result.end_time:g} s, "
            f"{len(result.controlled)} vehicles driven by the ACC, {len(result.collisions)} collisions, "
            f"smallest spacing "
            + (f"{summary['min_spacing_m']:.2f} m" if summary["min_spacing_m"] is not None else "-")
        )
        if alone is not None:
            print(
                _side_by_side(
                    {
                        "with ACC": summary,
                        "SUMO's ACC": summary["sumo_acc"],
                        "SUMO alone": summary["sumo_alone"],
                    }
                )
            )
        print(f"written to {out}")
    return 0


#: Collisions are counted as physical overlap, reported and left in the network, unless
#: the user's options after -- say otherwise (later options win).
_COLLISION_DEFAULTS = ("--collision.mingap-factor", "0", "--collision.action", "warn")


def _check_config(config: str, vtypes: list[str], sumo_args: list[str]) -> None:
    """One-line errors for a missing or malformed configuration file, before SUMO starts.

    A ``--vtype`` that the configuration's route and additional files define but
    no vehicle, flow or trip of theirs uses is refused here (known before the
    run); one no vehicle of the run had is refused at its end
    (:func:`_require_controlled`).
    """
    import xml.etree.ElementTree as ET

    from runner.commands.common import UserError

    path = Path(config)
    if not path.is_file():
        raise UserError(f"no SUMO configuration at {config}")
    try:
        ET.parse(path)
    except ET.ParseError as exc:
        raise UserError(f"{config} is not a SUMO configuration (XML): {exc}") from None
    if not vtypes or any(arg in _FILE_OPTIONS for arg in sumo_args):
        return  # nothing to check, or SUMO is given other route files than the configuration's
    from runner.sumo.fleet import vtypes_in_routes
    from runner.sumo.native_acc import config_additional_files

    files = config_additional_files(path, "route-files") + config_additional_files(path)
    found = vtypes_in_routes(files)
    if found is None:
        return  # a file SUMO may read but this check cannot: SUMO's own check and the end of the run decide
    used, defined, distributions = found
    for vtype in vtypes:
        if vtype in distributions:
            members = ", ".join(sorted(distributions[vtype]))
            raise UserError(
                f"--vtype {vtype} is a vTypeDistribution of {config}: its vehicles have one of its vTypes "
                f"({members}); give those"
            )
        if vtype in defined and vtype not in used:
            raise UserError(f"--vtype {vtype}: no vehicle, flow or trip of {config} has this vType")


#: SUMO options that bring other vehicles than the configuration's route and additional files.
_FILE_OPTIONS = frozenset(("-r", "--route-files", "-a", "--additional-files"))


def _require_controlled(result, args: argparse.Namespace) -> None:
    """A run in which the ACC drove no vehicle (and penetration > 0) is an error: nothing is written."""
    from runner.commands.common import UserError

    if result.controlled or args.penetration == 0:
        return
    what = ", ".join([*(f"vType {v}" for v in args.vtypes), *(f"vehicle {v}" for v in args.vehicles)])
    raise UserError(
        f"no vehicle was driven by the ACC: no {what or 'passenger-class vehicle'} was in the network "
        f"before t = {result.end_time:g} s"
    )


def _alone_summary(result) -> dict:
    return {
        "collisions": len(result.collisions),
        "steps": result.n_steps,
        "controlled_vehicles": len(result.controlled),
        "wall_time_s": result.wall_time_s,
        "sumo_step_time_s": result.sumo_step_time_s,
        **result.traffic,
    }


def _side_by_side(runs: dict[str, dict]) -> str:
    """One row per run: arrivals, collisions, emergency stops, teleports, mean travel time, wall time."""
    keys = ("arrived", "collisions", "emergency_stops", "teleported", "mean_travel_time_s", "wall_time_s")
    head = f"{'run':<12}" + "".join(f"{k:>20}" for k in keys)
    rows = [head]
    for name, row in runs.items():
        cells = []
        for k in keys:
            value = row.get(k)
            cells.append(f"{value:>20.1f}" if isinstance(value, float) else f"{value!s:>20}")
        rows.append(f"{name:<12}" + "".join(cells))
    return "\n".join(rows)
