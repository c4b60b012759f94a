"""One network, several SUMO seeds: the spread of the traffic figures of SUMO alone and the network ACC.

A single run's waiting and arrival counts move a lot with the traffic's random draws (departure
lanes, speed factors); this prints them per SUMO ``--seed`` and their mean, for SUMO alone and the
network ACC with a share ``--penetration`` of the passenger-class vehicles controlled (default all)
at θ = 0 and 0.3 s (``--delays``; the example controller, step 0.1 s, collisions as physical
overlap). ``--sumo-acc`` adds SUMO's own ACC model on the same vehicles. With ``--lane`` also the
longest time a vehicle stood on that lane with nothing within 15 m ahead (a wait at a lane's end).
With ``--ka`` the controlled vehicles get the example set with that acceleration gain instead
(``--ka 0``: string stable at θ = 0, :mod:`analysis.spectrum.string_stability`). ``--corridor``
runs the traffic benchmark's saturated corridor (:data:`sumo_scenarios.corridor.SATURATED_FLOWS`,
1,200 s) instead of a configuration file; ``--corridor-flows default`` the corridor's default flows
(600 s), ``--on-ramp acceleration-lane`` its on-ramp as an acceleration lane
(:func:`sumo_scenarios.corridor.corridor_network`).

    python scripts/seed_spread.py                        # SUMO's ramp.sumocfg, seeds 1-6
    python scripts/seed_spread.py CFG --seeds 1,2,3 --lane edge_0
    python scripts/seed_spread.py --ka 0
    python scripts/seed_spread.py --penetration 0.3 --no-pull-out
    python scripts/seed_spread.py --corridor --penetration 0.3 --delays 0.3 --sumo-acc --seeds 1,2,3,4
    python scripts/seed_spread.py --corridor --corridor-flows default --on-ramp acceleration-lane --seeds 1,2,3,4
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acc_controller.network_profile import NetworkProfile  # noqa: E402
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams  # noqa: E402
from analysis.traffic.standstill import longest_free_standstill_s  # noqa: E402
from runner.sumo.plug import run_plugged  # noqa: E402
from scripts.network_table import STEP  # noqa: E402  (the same SUMO options as the table)
from sumo_scenarios.corridor import ON_RAMPS, SATURATED_FLOWS, corridor_config  # noqa: E402
from sumo_scenarios.shipped import GAME_DIR  # noqa: E402

RAMP = GAME_DIR / "ramp.sumocfg"
STEP_S = float(STEP[STEP.index("--step-length") + 1])
FIGURES = ("arrived", "stuck", "stuck_at_road", "teleported", "collisions")
#: Simulated seconds of the ``--corridor`` runs: the traffic benchmark's, and with the default flows.
CORRIDOR_END_S = {"saturated": 1200.0, "default": 600.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "config", nargs="?", default=str(RAMP), help="a .sumocfg (default: SUMO's ramp.sumocfg)"
    )
    where.add_argument("--corridor", action="store_true", help="the traffic benchmark's saturated corridor")
    parser.add_argument("--seeds", default="1,2,3,4,5,6", help="SUMO seeds, comma-separated")
    parser.add_argument(
        "--lane",
        default="gneE7_0",
        help="lane of the standstill measure ('' for none; with --corridor: its acceleration lane BB2_0, if any)",
    )
    parser.add_argument("--ka", type=float, help="the example set with this acceleration gain ka (1/s)")
    parser.add_argument(
        "--penetration", type=float, default=1.0, help="share of the passenger cars controlled (default 1)"
    )
    parser.add_argument(
        "--delays", default="0,0.3", help="sensing delays θ (s) of the ACC runs, comma-separated"
    )
    parser.add_argument(
        "--sumo-acc", action="store_true", help="also SUMO's own ACC model on the same vehicles"
    )
    parser.add_argument(
        "--no-pull-out", dest="pull_out", action="store_false", help="the ACC starts itself at yield lines"
    )
    parser.add_argument(
        "--corridor-flows",
        choices=tuple(CORRIDOR_END_S),
        default="saturated",
        help="with --corridor: the benchmark's saturated flows, 1,200 s (default), or the default ones, 600 s",
    )
    parser.add_argument(
        "--on-ramp", choices=tuple(ON_RAMPS), default="yield", help="with --corridor: how its on-ramp joins"
    )
    args = parser.parse_args()
    profile = NetworkProfile(pull_out=args.pull_out)
    params = EXAMPLE_CONTROLLER if args.ka is None else dataclasses.replace(EXAMPLE_CONTROLLER, ka=args.ka)
    seeds = [int(s) for s in args.seeds.split(",")]
    delays = [float(d) for d in args.delays.split(",")]
    lane = args.lane
    if args.corridor:  # the standstill at the acceleration lane's end, if it has one
        lane = "BB2_0" if args.on_ramp == "acceleration-lane" else ""
    columns = [*FIGURES, *(["free standstill (s)"] if lane else [])]
    share = "" if args.penetration == 1 else f" {args.penetration:g}"
    runs = [("SUMO alone", "sumo", 0.0)]
    if args.sumo_acc:
        runs.append((f"SUMO's ACC{share}", "sumo-acc", delays[0]))
    runs += [(f"ACC{share}, θ={d:g}", "plugin", d) for d in delays]
    with tempfile.TemporaryDirectory() as tmp:
        config, end = args.config, None
        if args.corridor:
            end = CORRIDOR_END_S[args.corridor_flows]
            flows = SATURATED_FLOWS if args.corridor_flows == "saturated" else {}
            config = corridor_config(tmp, end=end, on_ramp=args.on_ramp, **flows)
        print(f"| run | SUMO seed | {' | '.join(columns)} |")
        print("|" + "---|" * (len(columns) + 2))
        for name, driver, delay in runs:
            rows = []
            for seed in seeds:
                result = run_plugged(
                    config, vclasses=("passenger",), penetration=args.penetration, seed=1, profile=profile,
                    params=params, sensing=SensingParams(delay=delay), response=ResponseParams(),
                    end=end, sumo_args=[*STEP, "--seed", str(seed), "--no-warnings"], driver=driver,
                    record_every=1 if lane else 10,
                )  # fmt: skip
                t = result.traffic
                row = [t["arrived"], t["stuck"], t["stuck_at_road"], t["teleported"], len(result.collisions)]
                if lane:
                    standstill = (
                        longest_free_standstill_s(result.states, lane, step_s=STEP_S)
                        if driver == "plugin"
                        else None
                    )
                    row.append(standstill)
                rows.append(row)
                print(
                    f"| {name} | {seed} | " + " | ".join("-" if v is None else f"{v:g}" for v in row) + " |",
                    flush=True,
                )
            means = [
                "-" if any(r[j] is None for r in rows) else f"{sum(r[j] for r in rows) / len(rows):.1f}"
                for j in range(len(columns))
            ]
            print(f"| {name} | mean | " + " | ".join(means) + " |", flush=True)


if __name__ == "__main__":
    main()
