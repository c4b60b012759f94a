"""Benchmark of batch execution: SUMO cut-in runs on a local pool of 1 and 2 processes.

2,000 SUMO runs (the aggressive cut-in at step 0.1 s; 200 parameter sets of
the shipped catalogue × 5 sensing delays × 2 anticipations) through
:func:`runner.batches.driver.run_batch` with ``jobs=1`` and ``jobs=2``, each into a
fresh results folder, in two modes:

* ``packed`` (the default of ``cutin-acc batch``): the cut-ins that share a
  time grid, sensing and response run together in one SUMO simulation
  (:mod:`runner.sumo.packed`), up to 100 per simulation;
* ``single`` (``--no-packing``): one SUMO simulation per run
  (:func:`runner.sumo.simulation.run_cutin`).

The wall time includes everything a user waits for (pool start, expansion,
Parquet writes), except the one-time start of the local pool's fork server
(:mod:`runner.batches.worker_start`), which every process pays once and
``cutin-acc batch`` overlaps with its own imports: the benchmark starts it
and runs a 10-run warm-up batch first, and prints how long that first batch
took against the same batch again. Prints runs per second for each, the scaling ratio 2 jobs /
1 job per mode, the targets (≥ 100 runs/s with 2 jobs, scaling ≥ 1.7×), the
time of one run inside a worker (median of ``wall_time_s``; for a packed run
its share of the simulation), the CPU the worker processes got (their CPU
time over the wall time: 2.0 means two full cores; on a shared machine the
scaling cannot exceed it; read after each batch, see :class:`_WorkerCpu`) and whether every batch gave identical results.

Each mode runs ``--repeats`` times (default 3) with the pool sizes
alternating; the scaling ratio is the median of the repeats' paired ratios,
with their range and how much longer a run took in a worker with both cores
busy (which caps the ratio at 2 / (1 + that); 0 to 3 % on this shared 2-core
machine when nothing else in the benchmark's process competes for the cores).

Run: ``python benchmarks/batch.py [--runs 2000] [--jobs 1 2] [--modes packed single] [--repeats 3]
[--pack-size N]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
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


class _WorkerCpu:
    """CPU time (s) of the worker processes of the batches run inside the ``with`` block.

    Read when the workers have ended, from the kernel's accounts of reaped
    children: this process's own (spawned workers are its children) and those
    of its children that exist when the block starts (forked workers are
    children of the fork server, which reaps them as they exit; psutil reads
    its ``children_user``/``children_system`` times). Nothing samples while the
    batch runs: a sampler in the driver took CPU from the workers it measured
    (a 20 ms psutil sampler slowed a run by several per cent with both cores busy).
    """

    def __init__(self) -> None:
        import psutil

        self._me = psutil.Process()

    def _reaped_s(self) -> float:
        import psutil

        own = resource.getrusage(resource.RUSAGE_CHILDREN)
        total = own.ru_utime + own.ru_stime
        for child in self._parents:
            try:
                times = child.cpu_times()
            except psutil.Error:
                continue
            total += times.children_user + times.children_system
        return total

    def __enter__(self) -> _WorkerCpu:
        self._parents = self._me.children()  # the fork server (and multiprocessing's resource tracker)
        self._before = self._reaped_s()
        return self

    def __exit__(self, *exc: object) -> None:
        self.seconds = self._reaped_s() - self._before


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2000, help="SUMO runs per measurement (default 2000)")
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 2], help="pool sizes (default 1 2)")
    parser.add_argument("--repeats", type=int, default=3, help="paired repeats per mode (default 3)")
    parser.add_argument(
        "--pack-size",
        type=int,
        help="cut-ins per packed SUMO simulation (default: the batch's own, DEFAULT_CHUNK_SIZES['sumo'])",
    )
    parser.add_argument(
        "--modes",
        nargs="+",
        choices=("packed", "single"),
        default=["packed", "single"],
        help="packed and/or single (default both)",
    )
    args = parser.parse_args()

    from runner.batches.driver import run_batch
    from sumo_scenarios.sweep import parse_sweep

    spec = parse_sweep(sweep_text(args.runs))
    from runner.batches.worker_start import start_worker_server

    start_worker_server()  # as `cutin-acc batch` does before importing the driver
    warm_up = parse_sweep(sweep_text(10))
    first_and_second = []
    with tempfile.TemporaryDirectory(prefix="cutin-acc-warmup-") as tmp:
        for k in range(2):
            start = time.perf_counter()
            run_batch(warm_up, Path(tmp) / str(k), jobs=max(args.jobs), start_method="forkserver")
            first_and_second.append(time.perf_counter() - start)
    print(
        f"warm-up: the first batch in this process ({warm_up.n_runs} runs, {max(args.jobs)} jobs) took "
        f"{first_and_second[0]:.2f} s, the same batch again {first_and_second[1]:.2f} s (the fork "
        "server's start with the worker code, once per process)"
    )
    print(
        f"{spec.n_runs} SUMO runs (aggressive cut-in, step 0.1 s); "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start"
    )
    pack_sizes = None if args.pack_size is None else {"sumo": args.pack_size}
    measured: dict[tuple[str, int], list[tuple[float, float, float, float]]] = {}
    frames = {}
    with tempfile.TemporaryDirectory(prefix="cutin-acc-bench-") as tmp:
        for mode in args.modes:
            for repeat in range(args.repeats):
                # Pool sizes alternate within each repeat (and their order flips every repeat), so
                # that a slow minute of this shared machine hits both sides of a paired ratio.
                order = args.jobs if repeat % 2 == 0 else args.jobs[::-1]
                for jobs in order:
                    with _WorkerCpu() as cpu:
                        start = time.perf_counter()
                        summary = run_batch(
                            spec,
                            Path(tmp) / f"{mode}{jobs}-{repeat}",
                            jobs=jobs,
                            packing=mode == "packed",
                            chunk_sizes=pack_sizes,
                            start_method="forkserver",  # as `cutin-acc batch`
                        )
                        wall = time.perf_counter() - start
                    if summary.n_failed:
                        error = summary.results.loc[summary.results.status == "failed", "error"].iloc[0]
                        print(f"  {mode}, jobs {jobs}: {summary.n_failed} runs failed, e.g. {error}")
                    per_run = summary.results["wall_time_s"].median()
                    measured.setdefault((mode, jobs), []).append(
                        (wall, spec.n_runs / wall, per_run, cpu.seconds / wall)
                    )
                    frames[mode, jobs, repeat] = summary.results.drop(columns=["wall_time_s"])
    print()
    print(
        f"{'mode':>6}  {'jobs':>4}  {'wall (s)':>9}  {'runs/s':>8}  {'one run in a worker (ms)':>25}  "
        f"{'CPU the workers got (cores)':>28}   (median of {args.repeats} repeats)"
    )
    median = {key: [statistics.median(column) for column in zip(*rows)] for key, rows in measured.items()}
    for (mode, jobs), (wall, rate, per_run, cores) in median.items():
        print(f"{mode:>6}  {jobs:>4}  {wall:>9.2f}  {rate:>8.1f}  {1e3 * per_run:>25.2f}  {cores:>28.2f}")
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")
    print()
    for mode in args.modes:
        if (mode, 1) in measured and (mode, 2) in measured:
            one, two = measured[mode, 1], measured[mode, 2]
            ratios = [b[1] / a[1] for a, b in zip(one, two)]
            slower = [b[2] / a[2] - 1.0 for a, b in zip(one, two)]
            rate2 = median[mode, 2][1]
            scaling = statistics.median(ratios)
            print(
                f"{mode}: {rate2:.1f} runs/s with 2 jobs (target >= {TARGET_RUNS_PER_S:.0f}: "
                f"{'met' if rate2 >= TARGET_RUNS_PER_S else 'NOT met'}); scaling 2 jobs / 1 job "
                f"{scaling:.2f}x, median of {len(ratios)} paired repeats (range {min(ratios):.2f}-"
                f"{max(ratios):.2f}; target >= {TARGET_SCALING}x: {'met' if scaling >= TARGET_SCALING else 'NOT met'}); "
                f"a run in a worker took {100 * statistics.median(slower):+.0f} % "
                f"({100 * min(slower):+.0f} to {100 * max(slower):+.0f} %) with both cores busy"
            )
    if "packed" in args.modes and "single" in args.modes:
        for jobs in args.jobs:
            if ("packed", jobs) in median and ("single", jobs) in median:
                gain = median["packed", jobs][1] / median["single", jobs][1]
                print(f"packed / single with {jobs} job(s): {gain:.1f}x")
    if len(frames) > 1:
        first, *others = frames.values()
        same = all(first.equals(other) for other in others)
        print(f"identical results across modes and pool sizes: {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
