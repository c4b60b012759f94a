"""Network profile in traffic: KPIs and wall time of the plugin beside SUMO alone, in one run.

Runs a configuration (default: the generated corridor, :mod:`sumo_scenarios.corridor`, 20 simulated
minutes at step 0.1 s, 6,000 vehicles/h offered: about 2,000 vehicles) six ways, alternating,
``--repeats`` times: SUMO alone (its own driver model on every vehicle); SUMO's own ACC model
(``carFollowModel="ACC"``) and ``cutin-acc``'s network ACC on the same seeded 30 % and on 100 %
of the passenger cars; and the network ACC on 100 % with the example set's acceleration
feedback removed (``ka = 0``: string stable at θ = 0, the same time gap), whose traffic is close
to SUMO's ACC's, so that its ratio measures the plugin's cost at comparable traffic (the example
set is string unstable; its stop-and-go waves jam the corridor, and SUMO's own step costs more on
the jammed network). Prints per run the KPIs (arrivals, collisions, emergency stops,
teleports, vehicles waiting over 60 s and of those the ones the road itself held, mean travel
time, the share of controlled vehicle-steps the ACC's own law set, the mean number of vehicles in
the network), the wall time and the part of it inside SUMO's steps, and the wall-time ratios (whole ``run_plugged`` calls, medians of the paired
repeats): to SUMO alone, and the plugin's to SUMO's ACC on the same vehicles (the issue's
target: <= 2.0), also divided by the ratio of their mean vehicles in the network (the cost per
vehicle-step, where the plugin's slower traffic holds more vehicles at a time). Not a timed
test: a shared machine only changes the ratios' spread.

``--with VAR=VALUE`` runs the whole benchmark with that environment variable (the script restarts
itself with it), e.g. ``--with LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2``: with glibc's
``malloc`` SUMO's own step costs about 1.5× more per vehicle in the plugin's run than in SUMO's ACC
run, with jemalloc about the same (``benchmarks/sumo_step_cost.py``).

    python benchmarks/traffic.py [--config CFG] [--end S] [--delay S] [--repeats N] [--with VAR=VALUE]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acc_controller.network_profile import NetworkProfile  # noqa: E402
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams  # noqa: E402
from runner.sumo.plug import run_plugged  # noqa: E402
from sumo_scenarios.corridor import corridor_config  # noqa: E402

STEP = ["--step-length", "0.1", "--collision.mingap-factor", "0", "--collision.action", "warn"]


#: The example set without its acceleration feedback: string stable at θ = 0 (peak |G| = 1,
#: analysis.spectrum.string_stability), the same time gap and standstill spacing.
STRING_STABLE = dataclasses.replace(EXAMPLE_CONTROLLER, ka=0.0)


def one(
    config: Path, driver: str, penetration: float, delay: float, end: float | None, params=EXAMPLE_CONTROLLER
):
    start = time.perf_counter()
    result = run_plugged(
        config,
        vclasses=("passenger",),
        penetration=penetration,
        seed=1,
        profile=NetworkProfile(),
        params=params,
        sensing=SensingParams(delay=delay),
        response=ResponseParams(),
        end=end,
        sumo_args=STEP,
        record_every=10,
        driver=driver,
    )
    return time.perf_counter() - start, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, help="a .sumocfg (default: the generated corridor)")
    parser.add_argument("--end", type=float, default=1200.0, help="simulated seconds (default 1200)")
    parser.add_argument("--delay", type=float, default=0.3, help="sensing delay θ (s, default 0.3)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument(
        "--with", dest="setting", metavar="VAR=VALUE", help="run with this environment variable"
    )
    args = parser.parse_args()
    if args.setting:
        key, sep, value = args.setting.partition("=")
        if not sep or not key:
            parser.error(f"--with {args.setting!r}: expected VAR=VALUE")
        if os.environ.get(key) != value:  # restart with it: LD_PRELOAD and glibc tunables act at start-up
            os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, key: value})
    with tempfile.TemporaryDirectory() as tmp:
        config = args.config or corridor_config(
            tmp, end=args.end, main_flow=4500.0, ramp_flow=900.0, cross_flow=600.0
        )
        variants = {
            "SUMO alone": ("sumo", 1.0),
            "SUMO's ACC 30 %": ("sumo-acc", 0.3),
            "plugin 30 %": ("plugin", 0.3),
            "SUMO's ACC 100 %": ("sumo-acc", 1.0),
            "plugin 100 %": ("plugin", 1.0),
            "plugin 100 %, ka = 0": ("plugin", 1.0),
        }
        walls: dict[str, list[float]] = {k: [] for k in variants}
        sumo_walls: dict[str, list[float]] = {k: [] for k in variants}
        last = {}
        for _ in range(args.repeats):
            for name, (driver, pen) in variants.items():
                params = STRING_STABLE if name.endswith("ka = 0") else EXAMPLE_CONTROLLER
                wall, result = one(config, driver, pen, args.delay, args.end, params)
                walls[name].append(wall)
                sumo_walls[name].append(result.sumo_step_time_s)
                last[name] = result
    base = walls["SUMO alone"]
    print(f"{config if args.config else 'generated corridor'}: {args.end:g} s at step 0.1 s, θ = {args.delay} s, "
          f"{args.repeats} paired repeats" + (f", with {args.setting}" if args.setting else ""))  # fmt: skip
    head = ("run", "departed", "arrived", "collisions", "emerg. stops", "teleports", "waiting >60 s (at the road)",
            "mean travel (s)", "ACC law share", "mean vehicles in the network", "wall (s)", "in SUMO's steps (s)", "wall / SUMO alone",
            "plugin / SUMO's ACC", "plugin / SUMO's ACC per vehicle-step")  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name, result in last.items():
        t = result.traffic
        ratios = [w / b for w, b in zip(walls[name], base)]
        twin = name.replace("plugin", "SUMO's ACC").replace(", ka = 0", "")
        vs_native = per_vehicle = "-"
        if name.startswith("plugin"):
            paired = [w / b for w, b in zip(walls[name], walls[twin])]
            vs_native = f"{statistics.median(paired):.2f} ({min(paired):.2f}-{max(paired):.2f})"
            # the same ratio per vehicle-step: the plugin's traffic may hold more vehicles at a time
            load = t["mean_vehicles_in_network"] / last[twin].traffic["mean_vehicles_in_network"]
            per_vehicle = f"{statistics.median(paired) / load:.2f}" if load > 0 else "-"
        share = t.get("acc_law_share")
        cells = (name, t["departed"], t["arrived"], len(result.collisions), t["emergency_stops"], t["teleported"],
                 f"{t['stuck']} ({t['stuck_at_road']})", f"{t['mean_travel_time_s']:.1f}", "-" if share is None else f"{share:.3f}",
                 f"{t['mean_vehicles_in_network']:.0f}", f"{statistics.median(walls[name]):.2f}", f"{statistics.median(sumo_walls[name]):.2f}",
                 f"{statistics.median(ratios):.2f} ({min(ratios):.2f}-{max(ratios):.2f})", vs_native, per_vehicle)  # fmt: skip
        print("| " + " | ".join(str(c) for c in cells) + " |")


if __name__ == "__main__":
    main()
