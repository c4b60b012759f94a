"""``cutin-acc run``: one cut-in in SUMO with the external ACC controller on the follower."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from runner.commands.analytic import add_seed_argument
from runner.commands.common import add_scenario_arguments, output_folder, print_json, scenario_from_args

__all__ = ["add_parser", "run", "plot_run"]


def add_parser(subparsers) -> None:
    """Register ``run``."""
    parser = subparsers.add_parser(
        "run",
        help="run one cut-in in SUMO (libsumo) with the external ACC controller",
        description=(
            "Simulate the cut-in in SUMO: the original leader and the cut-in vehicle follow their "
            "scripted accelerations, the follower is driven every step by the external ACC controller "
            "(sensing delay, actuation lag, anticipation). Reports SUMO's collision verdict, the time "
            "to collision (TTC, s after the cut-in) and the minimum gap after the cut-in."
        ),
    )
    add_scenario_arguments(parser)
    parser.add_argument(
        "--out",
        metavar="DIR",
        help="write trajectories.parquet, outcome.json, cutin.png (position, speed and gap against "
        "time) and the SUMO files used (DIR/sumo) into DIR",
    )
    parser.add_argument(
        "--predictor",
        choices=("scheduled", "intent"),
        default="scheduled",
        help="how anticipation is realised: 'scheduled' (the sensor knows the scripted cut-in time; "
        "default) or 'intent' (predicted from the cut-in vehicle's lateral motion)",
    )
    add_seed_argument(parser)
    parser.add_argument(
        "--gui", action="store_true", help="watch the run in sumo-gui (through traci; needs a display)"
    )
    parser.add_argument("--fcd", action="store_true", help="also write SUMO's floating car data (with --out)")
    parser.add_argument(
        "--ssm", action="store_true", help="equip the follower with SUMO's SSM device (with --out)"
    )
    parser.set_defaults(func=run)


def _format(scenario, result) -> str:
    o = result.outcome
    lines = [
        f"scenario {scenario.name}: SUMO {result.sumo_version}, step {scenario.time.step:g} s, "
        f"delay {scenario.sensing.delay:g} s, anticipation {scenario.sensing.anticipation:g} s "
        f"({result.predictor}; sensor on the cut-in vehicle from t = {result.switch_time:g} s), "
        f"response {scenario.response.mode}",
        f"  collision:   {'yes' if o.collision else 'no'}",
        f"  TTC:         {'-' if o.ttc is None else f'{o.ttc:.3f} s after the cut-in'}",
        f"  minimum gap: {o.min_gap:.3f} m at t = {o.t_min_gap:.3f} s",
    ]
    return "\n".join(lines)


def plot_run(result, path: Path, title: str = "") -> Path:
    """Position, speed and gap of the three vehicles against time (like the study's Fig. 3)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = result.trajectories
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 8.0), sharex=True)
    styles = {"follower": "C0", "leader": "C2", "cutin": "C3"}
    labels = {"follower": "follower (ACC)", "leader": "original leader", "cutin": "cut-in vehicle"}
    for role, colour in styles.items():
        part = tr[tr.vehicle == role]
        axes[0].plot(part.time, part.position, color=colour, label=labels[role])
        axes[1].plot(part.time, part.speed, color=colour, label=labels[role])
    gap = result.gap()
    axes[2].plot(gap.index, gap.values, color="C3", label="gap to the cut-in vehicle")
    f = tr[tr.vehicle == "follower"].set_index("time").position
    lead = tr[tr.vehicle == "leader"].set_index("time").position
    lead_gap = (lead - f - result.vehicle_length).values
    axes[2].plot(f.index, lead_gap, color="C2", ls="--", label="gap to the leader")
    axes[2].axhline(0.0, color="k", lw=0.8)
    for ax in axes:
        ax.axvline(0.0, color="0.5", lw=0.8, ls=":")
        if math.isfinite(result.switch_time) and result.switch_time != 0.0:
            ax.axvline(result.switch_time, color="C1", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    o = result.outcome
    if o.collision and o.ttc is not None:
        axes[2].plot([o.ttc], [0.0], "kx", label=f"collision, TTC {o.ttc:.2f} s")
    axes[2].plot([o.t_min_gap], [o.min_gap], "ko", ms=4, label=f"min gap {o.min_gap:.2f} m")
    axes[0].set_ylabel("position (m)")
    axes[1].set_ylabel("speed (m/s)")
    axes[2].set_ylabel("gap (m)")
    axes[2].set_xlabel("time after the cut-in (s)")
    axes[0].legend(loc="upper left", fontsize=8)
    axes[2].legend(loc="best", fontsize=8)
    if title:
        axes[0].set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run(args: argparse.Namespace) -> int:
    """Run ``run``."""
    from runner.commands.common import UserError
    from runner.sumo.session import SessionError, SumoError, require_display
    from runner.sumo.simulation import run_cutin

    scenario = scenario_from_args(args)
    if (args.fcd or args.ssm) and not args.out:
        raise UserError("--fcd and --ssm write files: give --out DIR")
    out = output_folder(args.out) if args.out else None
    if args.gui:
        try:
            require_display()  # before --out is written
        except SessionError as exc:
            raise UserError(str(exc)) from None
    try:  # run_cutin validates its inputs before it writes --out (DIR/sumo)
        result = run_cutin(
            scenario,
            out_dir=out,
            fcd=args.fcd,
            ssm=args.ssm,
            predictor=args.predictor,
            seed=args.seed,
            gui=args.gui,
        )
    except (SumoError, SessionError) as exc:
        raise UserError(str(exc)) from None
    payload = {
        "scenario": scenario.name,
        **result.outcome.to_json(),
        "collision_time": result.collision_time,
        "switch_time": result.switch_time if math.isfinite(result.switch_time) else None,
        "anticipated": result.anticipated,
        "predictor": result.predictor,
        "seed": args.seed,
        "sumo_version": result.sumo_version,
    }
    if out is not None:
        result.trajectories.to_parquet(out / "trajectories.parquet", index=False)
        (out / "outcome.json").write_text(json.dumps(payload, indent=2) + "\n")
        plot_run(result, out / "cutin.png", title=f"{scenario.name}: SUMO with the external ACC")
    if args.json:
        print_json(payload)
    else:
        print(_format(scenario, result))
        if out is not None:
            print(f"  wrote {out}/trajectories.parquet, outcome.json, cutin.png and sumo/")
    return 0
