"""Benchmark of batch execution: SUMO cut-in runs on a local pool of 1 and 2 processes.

2,000 SUMO runs (the aggressive cut-in at step 0.1 s; 200 parameter sets of
the shipped catalogue × 5 sensing delays × 2 anticipations) through
:func:`runner.batch.run_batch` with ``jobs=1`` and ``jobs=2``, each into a
fresh results folder, in two modes:

* ``packed`` (the default of ``cutin-acc batch``): the cut-ins that share a
  time grid, sensing and response run together in one SUMO simulation
  (:mod:`runner.packed`), up to 200 per simulation;
* ``single`` (``--no-packing``): one SUMO simulation per run
  (:func:`runner.simulation.run_cutin`).

The wall time includes everything a user waits for (pool start, expansion,
Parquet writes). Prints runs per second for each, the scaling ratio 2 jobs /
1 job per mode, the targets (≥ 100 runs/s with 2 jobs, scaling ≥ 1.7×), the
time of one run inside a worker (median of ``wall_time_s``; for a packed run
its share of the simulation), the CPU the worker processes got (their CPU
time over the wall time: 2.0 means two full cores; on a shared machine the
scaling cannot exceed it) and whether every batch gave identical results.

Run: ``python benchmarks/batch.py [--runs 2000] [--jobs 1 2] [--modes packed single]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: Targets of the issue.
TARGET_RUNS_PER_S = 100.0
TARGET_SCALING = 1.7
#: Delays and anticipations swept (with 200 parameter sets: 2,000 runs).
DELAYS = (0.0, 0.1, 0.2, 0.3, 0.4)
ANTICIPATIONS = (0.0, 0.5)


def sweep_text(n_runs: int) -> str:
    per_set = len(DELAYS) * len(ANTICIPATIONS)
    n_sets = max(1, n_runs // per_set)
    return f"""
name = "benchmark"
engines = ["sumo"]
[base]
scenario = "aggressive"
[base.set]
time.step = 0.1
[axes]
sensing.delay = {list(DELAYS)}
sensing.anticipation = {list(ANTICIPATIONS)}
catalogue = {{ source = "default", n_sets = {n_sets} }}
"""


def _children_cpu_s() -> float:
    """User + system CPU time (s) of the finished child processes (the pool's workers)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2000, help="SUMO runs per measurement (default 2000)")
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 2], help="pool sizes (default 1 2)")
    parser.add_argument(
        "--modes",
        nargs="+",
        choices=("packed", "single"),
        default=["packed", "single"],
        help="packed and/or single (default both)",
    )
    args = parser.parse_args()

    from runner.batch import run_batch
    from sumo_scenarios.sweep import parse_sweep

    spec = parse_sweep(sweep_text(args.runs))
    print(
        f"{spec.n_runs} SUMO runs (aggressive cut-in, step 0.1 s); "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start"
    )
    measured = {}
    frames = {}
    with tempfile.TemporaryDirectory(prefix="cutin-acc-bench-") as tmp:
        for mode in args.modes:
            for jobs in args.jobs:
                cpu_before = _children_cpu_s()
                start = time.perf_counter()
                summary = run_batch(spec, Path(tmp) / f"{mode}{jobs}", jobs=jobs, packing=mode == "packed")
                wall = time.perf_counter() - start
                cores = (_children_cpu_s() - cpu_before) / wall
                if summary.n_failed:
                    error = summary.results.loc[summary.results.status == "failed", "error"].iloc[0]
                    print(f"  {mode}, jobs {jobs}: {summary.n_failed} runs failed, e.g. {error}")
                per_run = summary.results["wall_time_s"].median()
                measured[mode, jobs] = (wall, spec.n_runs / wall, per_run, cores)
                frames[mode, jobs] = summary.results.drop(columns=["wall_time_s"])
    print()
    print(
        f"{'mode':>6}  {'jobs':>4}  {'wall (s)':>9}  {'runs/s':>8}  {'one run in a worker (ms)':>25}  "
        f"{'CPU the workers got (cores)':>28}"
    )
    for (mode, jobs), (wall, rate, per_run, cores) in measured.items():
        print(f"{mode:>6}  {jobs:>4}  {wall:>9.1f}  {rate:>8.1f}  {1e3 * per_run:>25.2f}  {cores:>28.2f}")
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")
    print()
    for mode in args.modes:
        if (mode, 1) in measured and (mode, 2) in measured:
            rate2 = measured[mode, 2][1]
            scaling = rate2 / measured[mode, 1][1]
            print(
                f"{mode}: {rate2:.1f} runs/s with 2 jobs (target >= {TARGET_RUNS_PER_S:.0f}: "
                f"{'met' if rate2 >= TARGET_RUNS_PER_S else 'NOT met'}); scaling 2 jobs / 1 job "
                f"{scaling:.2f}x (target >= {TARGET_SCALING}x: {'met' if scaling >= TARGET_SCALING else 'NOT met'})"
            )
    if "packed" in args.modes and "single" in args.modes:
        for jobs in args.jobs:
            if ("packed", jobs) in measured and ("single", jobs) in measured:
                gain = measured["packed", jobs][1] / measured["single", jobs][1]
                print(f"packed / single with {jobs} job(s): {gain:.1f}x")
    if len(frames) > 1:
        first, *others = frames.values()
        same = all(first.equals(other) for other in others)
        print(f"identical results across modes and pool sizes: {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
