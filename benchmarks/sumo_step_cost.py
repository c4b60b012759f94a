"""Where the traffic benchmark's wall time goes: SUMO's own step on the plugin's traffic against its ACC's.

``benchmarks/traffic.py`` compares whole runs. This script splits them: each run (the corridor of
:mod:`sumo_scenarios.corridor`, every passenger car controlled, 20 simulated minutes at step 0.1 s)
goes in a fresh Python process of its own, so that no run inherits another's heap, and reports

* the wall time, the part of it inside SUMO's ``simulationStep`` (``sumo_step_time_s``) and the
  rest (the plugin's own reads, controller and writes; for SUMO's ACC run only the run's own
  bookkeeping);
* SUMO's step time per vehicle-step (µs), the number that would be equal in all drivers if the
  external control cost SUMO nothing per vehicle;
* the wall time per window of ``--window`` simulated seconds, and the mean number of vehicles in the
  network then, from the run's progress callback (every 100 steps).

The drivers alternate ``--repeats`` times: SUMO's own ACC model on the chosen vehicles, the plugin with
the example set's ``ka = 0`` (whose traffic is close to SUMO's ACC's: about the same arrivals and the
same vehicles in the network) and the plugin with the example set itself. Each ``--with VAR=VALUE``
adds a configuration in which every driver runs with that environment variable, for instance another
``malloc`` (``--with LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2``, Debian's
``libjemalloc2``) or a glibc tunable (``--with GLIBC_TUNABLES=glibc.malloc.hugetlb=1``): SUMO and
the plugin's numpy temporaries allocate from the same heap every step. Ratios to SUMO's ACC are taken
per repeat (the runs of one repeat follow each other, so they share the machine's state; on a shared
machine a single run's wall time moves by up to 40 %) and given as median (range). Not a timed test.

    python benchmarks/sumo_step_cost.py [--end S] [--repeats N] [--window S] [--runs acc,ka0,example]
                                         [--with VAR=VALUE ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from traffic import json_from_fresh_process, one  # noqa: E402  (benchmarks/traffic.py: the same settings)

from acc_controller.parameters import EXAMPLE_CONTROLLER  # noqa: E402
from sumo_scenarios.corridor import SATURATED_FLOWS, corridor_config  # noqa: E402

#: The runs: key -> (label, driver, the example set's ka or None for the example set itself).
RUNS = {
    "acc": ("SUMO's ACC", "sumo-acc", None),
    "ka0": ("plugin, ka = 0", "plugin", 0.0),
    "example": ("plugin, example set", "plugin", None),
}


def one_run(name: str, end: float, window: float, delay: float) -> dict:
    """One run in this process; returns its timings."""
    _, driver, ka = RUNS[name]
    params = EXAMPLE_CONTROLLER if ka is None else dataclasses.replace(EXAMPLE_CONTROLLER, ka=ka)
    windows: dict[int, list[float]] = {}  # window -> [wall (s), sum of vehicle counts, samples]
    clock = {"last": None}

    def progress(t: float, _controlled: int) -> None:
        now = time.perf_counter()
        if clock["last"] is not None:
            entry = windows.setdefault(int((t - 1e-9) // window), [0.0, 0.0, 0])
            entry[0] += now - clock["last"]
            entry[1] += vehicles_in_network()
            entry[2] += 1
        clock["last"] = now

    import libsumo

    vehicles_in_network = libsumo.vehicle.getIDCount
    with tempfile.TemporaryDirectory() as tmp:
        config = corridor_config(tmp, end=end, **SATURATED_FLOWS)
        wall, result = one(config, driver, 1.0, delay, end, params, progress)
    traffic = result.traffic
    vehicle_steps = traffic["mean_vehicles_in_network"] * end / 0.1
    return {
        "wall_s": wall,
        "sumo_step_s": result.sumo_step_time_s,
        "us_per_vehicle_step": 1e6 * result.sumo_step_time_s / vehicle_steps,
        "arrived": traffic["arrived"],
        "mean_vehicles": traffic["mean_vehicles_in_network"],
        "windows": {k: (w, n / c) for k, (w, n, c) in sorted(windows.items())},
    }


def spawn(name: str, args: argparse.Namespace, setting: str | None) -> dict:
    """``one_run`` in a fresh process (with the environment variable ``setting``, ``VAR=VALUE``, if given)."""
    command = [sys.executable, __file__, "--one", name, "--end", str(args.end), "--window", str(args.window),
               "--delay", str(args.delay)]  # fmt: skip
    return json_from_fresh_process(command, setting)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--end", type=float, default=1200.0, help="simulated seconds (default 1200)")
    parser.add_argument("--delay", type=float, default=0.3, help="sensing delay θ (s, default 0.3)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--window", type=float, default=200.0, help="window of the per-window wall times (s)")
    parser.add_argument(
        "--with",
        dest="settings",
        action="append",
        default=[],
        metavar="VAR=VALUE",
        help="also run every driver with this environment variable (repeatable)",
    )
    parser.add_argument(
        "--runs", default=",".join(RUNS), help=f"comma-separated runs (default: all of {', '.join(RUNS)})"
    )
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(one_run(args.one, args.end, args.window, args.delay)))
        return
    for setting in args.settings:
        if "=" not in setting:
            parser.error(f"--with {setting!r}: expected VAR=VALUE")
    names = [name.strip() for name in args.runs.split(",")]
    for name in names:
        if name not in RUNS:
            parser.error(f"--runs: unknown run {name!r} (one of {', '.join(RUNS)})")
    names = ["acc", *(name for name in dict.fromkeys(names) if name != "acc")]  # acc: every ratio's reference
    settings: list[str | None] = [None, *args.settings]
    runs: dict[tuple[str, str | None], list[dict]] = {}
    for _ in range(args.repeats):
        for setting in settings:
            for name in names:
                runs.setdefault((name, setting), []).append(spawn(name, args, setting))
                print(".", end="", flush=True, file=sys.stderr)
    print(file=sys.stderr)
    print(f"generated corridor, every passenger car controlled, {args.end:g} s at step 0.1 s, θ = {args.delay} s, "
          f"{args.repeats} alternating repeats, each run in a fresh process; medians (range)")  # fmt: skip
    head = ("run", "environment", "arrived", "mean vehicles", "wall (s)", "in SUMO's steps (s)", "plugin's own (s)",
            "SUMO's step per vehicle-step (µs)", "wall / SUMO's ACC", "SUMO's steps / SUMO's ACC's")  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))

    def spread(values: list[float], digits: int = 1) -> str:
        return f"{statistics.median(values):.{digits}f} ({min(values):.{digits}f}-{max(values):.{digits}f})"

    for (name, setting), rows in runs.items():
        base = runs[("acc", setting)]
        own = [r["wall_s"] - r["sumo_step_s"] for r in rows]
        wall_ratio = [r["wall_s"] / b["wall_s"] for r, b in zip(rows, base)]
        sumo_ratio = [r["sumo_step_s"] / b["sumo_step_s"] for r, b in zip(rows, base)]
        cells = (RUNS[name][0], setting or "-", rows[-1]["arrived"], f"{rows[-1]['mean_vehicles']:.0f}",
                 spread([r["wall_s"] for r in rows]), spread([r["sumo_step_s"] for r in rows]), spread(own),
                 spread([r["us_per_vehicle_step"] for r in rows], 2),
                 spread(wall_ratio, 2), spread(sumo_ratio, 2))  # fmt: skip
        print("| " + " | ".join(str(c) for c in cells) + " |")
    print(
        f"\nwall time (s) per {args.window:g}-s window, medians of the repeats [mean vehicles in the network]:"
    )
    for (name, setting), rows in runs.items():
        cells = []
        for k in sorted(rows[0]["windows"], key=int):
            walls = [r["windows"][k][0] for r in rows if k in r["windows"]]
            cells.append(f"{statistics.median(walls):.1f} [{rows[0]['windows'][k][1]:.0f}]")
        print(f"  {RUNS[name][0]} ({setting or 'default'}): " + "  ".join(cells))


if __name__ == "__main__":
    main()
