"""Network profile in traffic: KPIs and wall time of the plugin beside SUMO alone, in one run.

Runs a configuration seven ways, alternating,
``--repeats`` times: SUMO alone (its own driver model on every vehicle); SUMO's own ACC model
(``carFollowModel="ACC"``) and ``cutin-acc``'s network ACC on the same seeded 30 % and on 100 %
of the passenger cars; the network ACC on 100 % with the example set's acceleration
feedback removed (``ka = 0``: string stable at θ = 0, the same time gap), whose traffic is close
to SUMO's ACC's, so that its ratio measures the plugin's cost at comparable traffic (the example
set is string unstable; its stop-and-go waves jam the corridor, and SUMO's own step costs more on
the jammed network); and the floor (:func:`floor`): SUMO's ACC at 100 % plus the calls any
external controller of the network profile must make per vehicle and step, without computing
anything. Prints per run the KPIs (arrivals, collisions, emergency stops,
teleports, vehicles waiting over 60 s and of those the ones the road itself held, mean travel
time, the share of controlled vehicle-steps the ACC's own law set, the mean number of vehicles in
the network), the wall time and the part of it inside SUMO's steps, and the wall-time ratios (whole ``run_plugged`` calls, medians of the paired
repeats): to SUMO alone, and the plugin's (and the floor's) to SUMO's ACC on the same vehicles (the issue's
target: <= 2.0), also divided by the ratio of their mean vehicles in the network (the cost per
vehicle-step, where the plugin's slower traffic holds more vehicles at a time). Not a timed
test: a shared machine only changes the ratios' spread.

Networks (``--network``): ``corridor`` (default), the generated corridor of
:mod:`sumo_scenarios.corridor` at 6,000 vehicles/h offered, 20 simulated minutes at step 0.1 s:
2,000 vehicles offered, but its traffic light lets through about 1,800 vehicles/h, so only about
1,070 enter and the queue reaches back to the entry (a saturated network, where small
differences in the drivers' flow become large differences in queues); ``highway``, the wheel's
own ``highway/`` files (:func:`sumo_scenarios.shipped.shipped_highway_config`, a Bremen motorway
with an on-ramp, 8,100 vehicles/h offered): about 2,600 vehicles enter in 20 minutes and 2,400
arrive, with the same traffic under SUMO's ACC and the plugin's ``ka = 0`` set (the cost of the
plugin itself). ``--config`` runs a configuration of your own.

Each run goes in a fresh Python process of its own (``--in-process``: all in this one, as before
2026-12-20 evening), since a run's wall time depends on the heap it inherits: in one long process
SUMO's step in the plugin's later runs cost more. ``--with VAR=VALUE`` gives every run that
environment variable, e.g. ``--with LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2``
(``benchmarks/sumo_step_cost.py`` measures what the allocator does to SUMO's step).

    python benchmarks/traffic.py [--network corridor|highway | --config CFG] [--end S] [--delay S]
                                 [--repeats N] [--with VAR=VALUE] [--in-process]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import deque
from itertools import repeat
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acc_controller.network_profile import NetworkProfile  # noqa: E402
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams  # noqa: E402
from runner.sumo.plug import run_plugged  # noqa: E402
from sumo_scenarios.corridor import SATURATED_FLOWS, corridor_config  # noqa: E402
from sumo_scenarios.shipped import shipped_highway_config  # noqa: E402

STEP = ["--step-length", "0.1", "--collision.mingap-factor", "0", "--collision.action", "warn"]


#: The example set without its acceleration feedback: string stable at θ = 0 (peak |G| = 1,
#: analysis.spectrum.string_stability), the same time gap and standstill spacing.
STRING_STABLE = dataclasses.replace(EXAMPLE_CONTROLLER, ka=0.0)


def one(
    config: Path,
    driver: str,
    penetration: float,
    delay: float,
    end: float | None,
    params=EXAMPLE_CONTROLLER,
    progress=None,
):
    """One ``run_plugged`` call with the benchmark's settings; returns its wall time (s) and result."""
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
        progress=progress,
    )
    return time.perf_counter() - start, result


#: The runs, in their order: name -> (driver, penetration).
VARIANTS = {
    "SUMO alone": ("sumo", 1.0),
    "SUMO's ACC 30 %": ("sumo-acc", 0.3),
    "plugin 30 %": ("plugin", 0.3),
    "SUMO's ACC 100 %": ("sumo-acc", 1.0),
    "plugin 100 %": ("plugin", 1.0),
    "plugin 100 %, ka = 0": ("plugin", 1.0),
    "floor 100 %": ("sumo-acc", 1.0),
}


def measured(config: Path, name: str, delay: float, end: float) -> dict:
    """Run the variant ``name`` in this process; its wall time, SUMO's part, collisions and KPIs."""
    driver, penetration = VARIANTS[name]
    if name.startswith("floor"):
        return floor(config, penetration, end)
    params = STRING_STABLE if name.endswith("ka = 0") else EXAMPLE_CONTROLLER
    wall, result = one(config, driver, penetration, delay, end, params)
    return figures(wall, result.sumo_step_time_s, result)


def figures(wall: float, sumo_s: float, result) -> dict:
    """One run's printed figures: wall time, the time in SUMO's steps (s), collisions and KPIs."""
    return {
        "wall": wall,
        "sumo": sumo_s,
        "collisions": len(result.collisions),
        "traffic": json.loads(json.dumps(result.traffic, default=lambda o: o.item())),
    }


def floor(config: Path, penetration: float, end: float) -> dict:
    """SUMO's ACC run, plus the network plugin's unavoidable calls per chosen vehicle: its floor.

    The run of ``SUMO's ACC`` at ``penetration`` with, after every step, for every chosen vehicle
    in the network, what any external controller of the network profile must ask and tell SUMO,
    called as the plugin calls them (libsumo's SWIG functions driven by ``map()``): its leader
    (``getLeader``), its lane (``getLaneID``: the road's constraints change with it) and one speed
    write. The write is ``setSpeed(v, -1)``, a command that leaves SUMO's ACC driving, so the
    traffic stays that of SUMO's ACC and the difference to its run is what the calls cost, SUMO's
    steps made dearer by them included. No computation. Only in a process of its own (it replaces
    ``runner.sumo.plug.step_function``).
    """
    from libsumo import _libsumo

    import runner.sumo.plug as plug
    from runner.sumo.native_acc import TWIN_PREFIX

    get_leader, get_lane, set_speed = (
        _libsumo.vehicle_getLeader, _libsumo.vehicle_getLaneID, _libsumo.vehicle_setSpeed
    )  # fmt: skip
    get_type = _libsumo.vehicle_getTypeID
    sumo_time = [0.0]
    controlled: dict[str, None] = {}
    last_departed: list[tuple[str, ...]] = [()]

    def step_with_calls(conn):
        sim_step = _libsumo.simulation_step
        clock = time.perf_counter

        def step() -> None:
            before = clock()
            sim_step(0.0)
            sumo_time[0] += clock() - before
            for v in last_departed[0]:  # run_plugged switched its chosen ones to their ACC twin
                if get_type(v).startswith(TWIN_PREFIX):
                    controlled[v] = None
            for v in _libsumo.simulation_getArrivedIDList():
                controlled.pop(v, None)
            last_departed[0] = _libsumo.simulation_getDepartedIDList()
            ids = list(controlled)
            n = len(ids)
            # read as the plugin reads (into lists), then discarded: nothing is computed
            list(map(get_leader, ids, repeat(200.0, n)))
            list(map(get_lane, ids))
            deque(map(set_speed, ids, repeat(-1.0, n)), 0)

        return step

    plug.step_function = step_with_calls
    wall, result = one(config, "sumo-acc", penetration, 0.0, end)
    return figures(wall, sumo_time[0], result)


def json_from_fresh_process(command: list[str], setting: str | None) -> dict:
    """Run ``command`` (a Python process) with the environment variable ``setting`` (``VAR=VALUE``) if
    given; returns the JSON object of its last line of output (stderr passes through)."""
    env = dict(os.environ)
    if setting:
        key, _, value = setting.partition("=")
        env[key] = value
    out = subprocess.run(command, env=env, check=True, stdout=subprocess.PIPE, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def in_fresh_process(config: Path, name: str, args: argparse.Namespace) -> dict:
    """:func:`measured` in a new Python process (SUMO's warnings pass through to stderr)."""
    command = [sys.executable, __file__, "--config", str(config), "--one", name,
               "--delay", str(args.delay), "--end", str(args.end)]  # fmt: skip
    return json_from_fresh_process(command, args.setting)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--network",
        choices=("corridor", "highway"),
        default="corridor",
        help="corridor: the generated corridor (default); highway: the wheel's highway/ files",
    )
    where.add_argument("--config", type=Path, help="a .sumocfg of your own (instead of --network)")
    parser.add_argument("--end", type=float, default=1200.0, help="simulated seconds (default 1200)")
    parser.add_argument("--delay", type=float, default=0.3, help="sensing delay θ (s, default 0.3)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument(
        "--with", dest="setting", metavar="VAR=VALUE", help="run with this environment variable"
    )
    parser.add_argument(
        "--in-process", action="store_true", help="every run in this one process (the old way)"
    )
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measured(args.config, args.one, args.delay, args.end)))
        return
    if args.setting:
        key, sep, value = args.setting.partition("=")
        if not sep or not key:
            parser.error(f"--with {args.setting!r}: expected VAR=VALUE")
        if args.in_process and os.environ.get(key) != value:  # LD_PRELOAD and glibc tunables act at start-up
            os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, key: value})
    with tempfile.TemporaryDirectory() as tmp:
        if args.config:
            config, label = args.config, str(args.config)
        elif args.network == "highway":
            config, label = (
                shipped_highway_config(tmp, end=args.end),
                "the wheel's highway/ (Bremen motorway)",
            )
        else:
            config = corridor_config(tmp, end=args.end, **SATURATED_FLOWS)
            label = "generated corridor"
        runs: dict[str, list[dict]] = {k: [] for k in VARIANTS}
        for _ in range(args.repeats):
            for name in VARIANTS:
                if args.in_process:
                    runs[name].append(measured(config, name, args.delay, args.end))
                else:
                    runs[name].append(in_fresh_process(config, name, args))
    walls = {name: [r["wall"] for r in rows] for name, rows in runs.items()}
    base = walls["SUMO alone"]
    print(f"{label}: {args.end:g} s at step 0.1 s, θ = {args.delay} s, "
          f"{args.repeats} paired repeats, " + ("all in one process" if args.in_process else "each run in a fresh process")
          + (f", with {args.setting}" if args.setting else ""))  # fmt: skip
    head = ("run", "departed", "arrived", "collisions", "emerg. stops", "teleports", "waiting >60 s (at the road)",
            "mean travel (s)", "ACC law share", "mean vehicles in the network", "wall (s)", "in SUMO's steps (s)", "wall / SUMO alone",
            "plugin / SUMO's ACC", "plugin / SUMO's ACC per vehicle-step")  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name, rows in runs.items():
        last = rows[-1]
        t = last["traffic"]
        ratios = [w / b for w, b in zip(walls[name], base)]
        twin = name.replace("plugin", "SUMO's ACC").replace("floor", "SUMO's ACC").replace(", ka = 0", "")
        vs_native = per_vehicle = "-"
        if name.startswith(("plugin", "floor")):
            paired = [w / b for w, b in zip(walls[name], walls[twin])]
            vs_native = f"{statistics.median(paired):.2f} ({min(paired):.2f}-{max(paired):.2f})"
            # the same ratio per vehicle-step: the plugin's traffic may hold more vehicles at a time
            load = t["mean_vehicles_in_network"] / runs[twin][-1]["traffic"]["mean_vehicles_in_network"]
            per_vehicle = f"{statistics.median(paired) / load:.2f}" if load > 0 else "-"
        share = t.get("acc_law_share")
        sumo = statistics.median(r["sumo"] for r in rows)
        cells = (name, t["departed"], t["arrived"], last["collisions"], t["emergency_stops"], t["teleported"],
                 f"{t['stuck']} ({t['stuck_at_road']})", f"{t['mean_travel_time_s']:.1f}", "-" if share is None else f"{share:.3f}",
                 f"{t['mean_vehicles_in_network']:.0f}", f"{statistics.median(walls[name]):.2f}", f"{sumo:.2f}",
                 f"{statistics.median(ratios):.2f} ({min(ratios):.2f}-{max(ratios):.2f})", vs_native, per_vehicle)  # fmt: skip
        print("| " + " | ".join(str(c) for c in cells) + " |")


if __name__ == "__main__":
    main()
