"""One network, several SUMO seeds: the spread of the traffic figures of SUMO alone and the network ACC.

A single run's waiting and arrival counts move a lot with the traffic's random draws (departure
lanes, speed factors); this prints them per SUMO ``--seed`` and their mean, for SUMO alone and the
network ACC with every passenger-class vehicle controlled at θ = 0 and 0.3 s (the example
controller, step 0.1 s, collisions as physical overlap). With ``--lane`` also the longest time a
vehicle stood on that lane with nothing within 15 m ahead (a wait at a lane's end). With ``--ka``
the controlled vehicles get the example set with that acceleration gain instead (``--ka 0``: string
stable at θ = 0, :mod:`analysis.spectrum.string_stability`).

    python scripts/seed_spread.py                        # SUMO's ramp.sumocfg, seeds 1-6
    python scripts/seed_spread.py CFG --seeds 1,2,3 --lane edge_0
    python scripts/seed_spread.py --ka 0
    python scripts/seed_spread.py --penetration 0.3 --no-pull-out
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acc_controller.network_profile import NetworkProfile  # noqa: E402
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams  # noqa: E402
from analysis.traffic.standstill import longest_free_standstill_s  # noqa: E402
from runner.sumo.plug import run_plugged  # noqa: E402
from scripts.network_table import STEP  # noqa: E402  (the same SUMO options as the table)
from sumo_scenarios.shipped import GAME_DIR  # noqa: E402

RAMP = GAME_DIR / "ramp.sumocfg"
STEP_S = float(STEP[STEP.index("--step-length") + 1])
FIGURES = ("arrived", "stuck", "stuck_at_road", "teleported", "collisions")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "config", nargs="?", default=str(RAMP), help="a .sumocfg (default: SUMO's ramp.sumocfg)"
    )
    parser.add_argument("--seeds", default="1,2,3,4,5,6", help="SUMO seeds, comma-separated")
    parser.add_argument("--lane", default="gneE7_0", help="lane of the standstill measure ('' for none)")
    parser.add_argument("--ka", type=float, help="the example set with this acceleration gain ka (1/s)")
    parser.add_argument(
        "--penetration", type=float, default=1.0, help="share of the passenger cars controlled (default 1)"
    )
    parser.add_argument(
        "--no-pull-out", dest="pull_out", action="store_false", help="the ACC starts itself at yield lines"
    )
    args = parser.parse_args()
    profile = NetworkProfile(pull_out=args.pull_out)
    params = EXAMPLE_CONTROLLER if args.ka is None else dataclasses.replace(EXAMPLE_CONTROLLER, ka=args.ka)
    seeds = [int(s) for s in args.seeds.split(",")]
    columns = [*FIGURES, *(["free standstill (s)"] if args.lane else [])]
    print(f"| run | SUMO seed | {' | '.join(columns)} |")
    print("|" + "---|" * (len(columns) + 2))
    for name, driver, delay in (
        ("SUMO alone", "sumo", 0.0),
        ("ACC, θ=0", "plugin", 0.0),
        ("ACC, θ=0.3", "plugin", 0.3),
    ):
        rows = []
        for seed in seeds:
            result = run_plugged(
                args.config, vclasses=("passenger",), penetration=args.penetration, seed=1, profile=profile,
                params=params, sensing=SensingParams(delay=delay), response=ResponseParams(),
                end=None, sumo_args=[*STEP, "--seed", str(seed), "--no-warnings"], driver=driver,
            )  # fmt: skip
            t = result.traffic
            row = [t["arrived"], t["stuck"], t["stuck_at_road"], t["teleported"], len(result.collisions)]
            if args.lane:
                standstill = (
                    longest_free_standstill_s(result.states, args.lane, step_s=STEP_S)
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
