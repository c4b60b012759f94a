"""Cost of driving ACC vehicles with the plugin, against SUMO's native ACC model.

Two measurements, printed side by side in one run:

1. **Plugin overhead.** A 2-lane, 5 km highway with 500 ACC vehicles (a
   platoon of 250 per lane), run

   a. with SUMO's native ACC car-following model (``carFollowModel="ACC"``),
   b. with the same network and demand, every vehicle driven by the plugin
      (delay 0.3 s, the study's example gains),
   c. for reference, the floor of any external controller: the native run
      plus one ``getLeader`` and one ``setSpeed`` per vehicle and step with
      no computation,
   d. the same floor with the leader reads batched by a variable
      subscription: every vehicle subscribed once to ``VAR_LEADER`` with the
      same look-ahead (``vehicle.subscribeLeader(v, 200)``), one
      ``vehicle.getAllSubscriptionResults()`` per step, one ``setSpeed`` per
      vehicle,

   and reports the wall time per step and the ratios b/a, c/a and d/a
   (target b/a <= 2.0), each the median of the ratios of one repeat's paired
   runs (run seconds apart, so slow drifts of the machine's speed cancel).
2. **Single cut-in runs per second**, ``run_cutin(table1)`` from start to
   result, sequentially on one core (target >= 50/s), with SUMO's own
   start + close for one such run alongside.

Usage::

    python benchmarks/plugin_overhead.py [--steps 100] [--repeats 11] [--runs 100]

The machine's load average is printed with the results. On a shared machine
the speed of a core drifts by tens of per cent over seconds; the paired-repeat
medians are the figures least disturbed by that, the range shows how much it
moved, and best-of ratios are printed alongside.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from collections import deque
from itertools import repeat
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acc_controller.parameters import EXAMPLE_CONTROLLER, SensingParams  # noqa: E402
from runner.sumo.plugin import AccPlugin  # noqa: E402
from runner.sumo.session import Session  # noqa: E402
from runner.sumo.simulation import run_cutin  # noqa: E402
from sumo_scenarios.files import load_scenario  # noqa: E402
from sumo_scenarios.network import HighwaySpec, highway_network  # noqa: E402
from sumo_scenarios.sumo_inputs import write_sumo_inputs  # noqa: E402

N_VEHICLES = 500
SPACING = 16.0  # m, front-to-front in each lane
SPEED = 7.0  # m/s, near the example controller's equilibrium at that spacing


def _demand(folder: Path) -> Path:
    lines = [
        "<routes>",
        '    <vType id="acc" carFollowModel="ACC" length="5" minGap="2.5" maxSpeed="33.33" '
        'speedFactor="1" speedDev="0" sigma="0"/>',
        '    <route id="r" edges="highway"/>',
    ]
    per_lane = N_VEHICLES // 2
    for i in range(N_VEHICLES):
        pos = 10.0 + SPACING * (per_lane - 1 - i // 2)
        lines.append(
            f'    <vehicle id="v{i}" type="acc" route="r" depart="0" departLane="{i % 2}" '
            f'departPos="{pos:.2f}" departSpeed="{SPEED}" insertionChecks="none"/>'
        )
    lines.append("</routes>")
    path = folder / "platoon.rou.xml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _args(net: Path, routes: Path) -> list[str]:
    return [
        "-n", str(net), "-r", str(routes), "--step-length", "0.1", "--no-step-log", "true",
        "--no-warnings", "true", "--collision.action", "warn", "--time-to-teleport", "-1",
        "--xml-validation", "never", "--xml-validation.net", "never", "--xml-validation.routes", "never",
    ]  # fmt: skip


def _time_steps(args: list[str], mode: str, steps: int) -> tuple[float, float, int]:
    """Mean wall and CPU time (s) per step over ``steps`` steps, and the vehicle count at the end."""
    with Session(args) as session:
        conn = session.conn
        conn.simulationStep()  # insertion
        ids = list(conn.vehicle.getIDList())
        plugin = None
        if mode == "plugin":
            # The study's law, no cruise cap: the platoon starts near its equilibrium
            # (spacing 16 m at 7 m/s) and stays calm, like the other two variants, so
            # that SUMO's own work per step (lane-change checks) is comparable.
            plugin = AccPlugin(session, EXAMPLE_CONTROLLER, SensingParams(delay=0.3), vtypes=["acc"])
        elif mode == "floor":
            from libsumo import _libsumo

            get_leader, set_speed = _libsumo.vehicle_getLeader, _libsumo.vehicle_setSpeed
            for v in ids:
                conn.vehicle.setSpeedMode(v, 32)
        elif mode == "subscribed":
            from libsumo import _libsumo

            get_all, set_speed = _libsumo.vehicle_getAllSubscriptionResults, _libsumo.vehicle_setSpeed
            for v in ids:
                conn.vehicle.setSpeedMode(v, 32)
                conn.vehicle.subscribeLeader(v, 200.0)
            key = conn.constants.VAR_LEADER
        for _ in range(10):  # warm up
            conn.simulationStep()
            if plugin is not None:
                plugin.step()
        start, cpu = time.perf_counter(), time.process_time()
        for _ in range(steps):
            conn.simulationStep()
            if plugin is not None:
                plugin.step()
            elif mode == "floor":  # the plugin's own calling pattern: map() over the ids
                leaders = list(map(get_leader, ids, repeat(200.0)))
                deque(map(set_speed, ids, repeat(SPEED, len(leaders))), 0)
            elif mode == "subscribed":
                results = get_all()
                leaders = [results[v][key] for v in ids]
                deque(map(set_speed, ids, repeat(SPEED, len(leaders))), 0)
        wall = (time.perf_counter() - start) / steps
        return wall, (time.process_time() - cpu) / steps, conn.vehicle.getIDCount()


def plugin_overhead(steps: int, repeats: int) -> None:
    net = highway_network(HighwaySpec(length=5000.0, lanes=2, speed_limit=33.33))
    with tempfile.TemporaryDirectory() as tmp:
        args = _args(net, _demand(Path(tmp)))
        times: dict[str, list[float]] = {"native": [], "plugin": [], "floor": [], "subscribed": []}
        cpu: dict[str, list[float]] = {mode: [] for mode in times}
        counts: dict[str, int] = {}
        modes = list(times)
        for r in range(repeats):
            # Interleaved, in an order rotated every repeat, so that drifting load on the
            # machine hits all variants alike; each repeat gives one paired ratio.
            for mode in modes[r % len(modes) :] + modes[: r % len(modes)]:
                wall, cpu_time, count = _time_steps(args, mode, steps)
                times[mode].append(wall)
                cpu[mode].append(cpu_time)
                counts[mode] = count
    best = {mode: min(values) for mode, values in times.items()}
    median = {mode: statistics.median(values) for mode, values in times.items()}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"Plugin overhead: 2-lane 5 km highway, {N_VEHICLES} ACC vehicles, step 0.1 s, "
          f"{steps} steps x {repeats} repeats, load average {load:.1f} on {os.cpu_count()} cores "
          "(wall time per step: best / median)")  # fmt: skip
    labels = {
        "native": 'a  SUMO native ACC (carFollowModel="ACC")',
        "plugin": "b  plugin (delay 0.3 s, example gains)",
        "floor": "c  native + 1 getLeader + 1 setSpeed per vehicle, no computation",
        "subscribed": "d  as c, leaders by subscription: 1 getAllSubscriptionResults",
    }
    for mode, label in labels.items():
        print(f"  {label:<66s} {best[mode] * 1e3:7.3f} / {median[mode] * 1e3:7.3f} ms   "
              f"({counts[mode]} vehicles at the end)")  # fmt: skip
    for mode, name in (("plugin", "b/a"), ("floor", "c/a"), ("subscribed", "d/a")):
        paired = [x / a for x, a in zip(times[mode], times["native"])]
        paired_cpu = [x / a for x, a in zip(cpu[mode], cpu["native"])]
        target = ", target <= 2.0" if mode == "plugin" else ""
        print(f"  ratio {name} = {statistics.median(paired):.2f}: median of {repeats} paired repeats "
              f"(range {min(paired):.2f}-{max(paired):.2f}; CPU time {statistics.median(paired_cpu):.2f}; "
              f"best-of {best[mode] / best['native']:.2f}){target}")  # fmt: skip


def runs_per_second(n_runs: int) -> None:
    scenario = load_scenario("table1")
    run_cutin(scenario)  # warm up (network cache, imports)
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(n_runs):
        run_cutin(scenario)
    per_run = (time.perf_counter() - start) / n_runs
    per_run_cpu = (time.process_time() - cpu) / n_runs
    with tempfile.TemporaryDirectory() as tmp:
        inputs = write_sumo_inputs(scenario, tmp)
        start = time.perf_counter()
        for _ in range(n_runs):
            with Session(inputs.sumo_args()) as session:
                session.conn.simulationStep()
        sumo_only = (time.perf_counter() - start) / n_runs
    print(f"Single cut-in runs (table1, step 0.1 s, {len(scenario.time.times())} states), one core:")
    print(f"  run_cutin start to result:      {1.0 / per_run:6.1f} runs/s  ({per_run * 1e3:.2f} ms per run; "
          f"CPU time {per_run_cpu * 1e3:.2f} ms = {1.0 / per_run_cpu:.1f} runs/s), target >= 50/s")  # fmt: skip
    print(f"  of which SUMO start+close only: {sumo_only * 1e3:6.2f} ms per run (the floor: "
          f"{1.0 / sumo_only:.0f} runs/s)")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=100, help="timed steps per run (default 100)")
    parser.add_argument("--repeats", type=int, default=11, help="repeats of each variant (default 11)")
    parser.add_argument("--runs", type=int, default=100, help="cut-in runs to time (default 100)")
    args = parser.parse_args()
    plugin_overhead(args.steps, args.repeats)
    runs_per_second(args.runs)


if __name__ == "__main__":
    main()
