"""Benchmark of the critical anticipation φ* over a catalogue: root finding against grid and bisection.

φ* for every set of the shipped catalogue (334) at the 7 delays θ = 0, 0.05,
..., 0.3 s, for both responses (linear; max-braking with u_b = -5 m/s²), on
the study's aggressive cut-in, through :func:`analysis.measures.envelope.critical_anticipation`
(scan step 0.1 s, brackets shrunk below 1e-5 s; kernel tables built inside the
timed run, once per delay, shared by both responses).

Against the grid-and-bisection route on the same exact engine: every set at
every φ of a 1e-3 s grid on [0, θ - t_start] (one
:func:`analysis.engine.exact.evaluate_catalogue` call per grid point, all sets,
kernel shared), then bisection to 1e-4 s on each set whose φ* is not 0
(4 single-set solves each). Running that route in full takes most of an hour,
so it is timed on a random sample of grid points and of bisection solves and
scaled to the full count (printed); its kernel tables are the same as ours
and are counted once.

Run: ``python benchmarks/envelope.py [--sample 8]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from acc_controller.parameters import ResponseParams, SensingParams  # noqa: E402
from analysis.engine.exact import evaluate_catalogue  # noqa: E402
from analysis.engine.kernel import build_kernel  # noqa: E402
from analysis.measures.envelope import critical_anticipation  # noqa: E402
from sumo_scenarios.files import load_catalogue, load_scenario  # noqa: E402

DELAYS = tuple(round(0.05 * k, 2) for k in range(7))
RESPONSES = (ResponseParams(mode="linear"), ResponseParams(mode="max-braking", max_braking=-5.0))
GRID_STEP, BISECT_TOL = 1e-3, 1e-4


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sample", type=int, default=8, help="grid points and bisection solves timed per response"
    )
    args = parser.parse_args()
    catalogue = load_catalogue()
    base = load_scenario("aggressive")
    rng = np.random.default_rng(0)
    horizon = base.time.end - base.time.start

    # ours, in full (one cache per delay: its kernel tables and family tables serve both responses)
    results = {}
    t0 = time.perf_counter()
    for theta in DELAYS:
        cache: dict = {}
        for r in RESPONSES:
            s = replace(base, sensing=SensingParams(delay=theta), response=r)
            results[theta, r.mode] = critical_anticipation(s, catalogue, kernel_cache=cache)
    ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    for theta in DELAYS:
        build_kernel(catalogue, theta, horizon)
    kernels = time.perf_counter() - t0

    # grid and bisection, timed on samples at θ = 0.3 s (per grid point: all sets in one call)
    kernel = build_kernel(catalogue, 0.3, horizon)
    grid_total = bisect_total = 0.0
    n_grid_points = n_bisections = 0
    for r in RESPONSES:
        largest = 0.3 - base.time.start
        phis = rng.uniform(0.0, largest, args.sample)
        t0 = time.perf_counter()
        for phi in phis:
            s = replace(base, sensing=SensingParams(delay=0.3, anticipation=float(phi)), response=r)
            evaluate_catalogue(s, catalogue, kernel=kernel)
        per_point = (time.perf_counter() - t0) / args.sample
        sets = rng.integers(0, len(catalogue), args.sample)
        t0 = time.perf_counter()
        for m, phi in zip(sets, phis):
            s = replace(base, sensing=SensingParams(delay=0.3, anticipation=float(phi)), response=r)
            evaluate_catalogue(s, catalogue.subset(np.array([m])))
        per_solve = (time.perf_counter() - t0) / args.sample
        for theta in DELAYS:
            points = int(round((theta - base.time.start) / GRID_STEP)) + 1
            halvings = int(np.ceil(np.log2(GRID_STEP / BISECT_TOL)))
            needing = int(np.sum(results[theta, r.mode].value > 0))
            grid_total += points * per_point
            bisect_total += needing * halvings * per_solve
            n_grid_points += points
            n_bisections += needing * halvings
    brute = kernels + grid_total + bisect_total
    n_sets = len(catalogue)
    print(f"φ* of {n_sets} sets × {len(DELAYS)} delays × {len(RESPONSES)} responses = {n_sets * 14} roots")
    print(f"{'route':34s} {'time (s)':>10s}")
    print(f"{'root finding (this module)':34s} {ours:10.2f}   (of which kernel tables {kernels:.2f} s)")
    print(
        f"{'grid 1e-3 s + bisection 1e-4 s':34s} {brute:10.1f}   (kernels {kernels:.2f} s + "
        f"{n_grid_points} grid points × {n_sets} sets {grid_total:.1f} s + {n_bisections} bisection solves "
        f"{bisect_total:.1f} s; scaled from {args.sample} timed of each per response)"
    )
    print(f"{'ratio':34s} {brute / ours:10.0f}×")
    for r in RESPONSES:
        row = [results[theta, r.mode] for theta in DELAYS]
        nan = sum(int(np.isnan(x.value).sum()) for x in row)
        multi = sum(int((np.bincount(x.crossings.owner, minlength=n_sets) > 1).sum()) for x in row)
        print(
            f"  {r.mode:12s} sets needing φ* > 0 per delay: {[int((x.value > 0).sum()) for x in row]}; "
            f"none up to θ - t_start: {nan}; sets with several sign changes: {multi}"
        )


if __name__ == "__main__":
    main()
