"""Benchmark: 1,000 analytic-vs-SUMO comparisons at step 0.1 s.

40 parameter sets of the default catalogue × 25 cut-in conditions (Δs_c, Δv_c
each on 5 values from -5 to 0) of the aggressive scenario. The SUMO part runs
every case with :func:`runner.sumo.simulation.run_cutin` (one process, one
simulation at a time); the analytic part computes all trajectories on SUMO's
steps in one call of :func:`analysis.engine.exact.follower_trajectories` plus the
exact outcomes of :func:`analysis.engine.exact.evaluate_catalogue`; then the
agreement figures of every case. Prints the time per comparison split into
the two parts. Target: <= 60 s for the 1,000 comparisons.

Run: ``python benchmarks/compare.py [--n-sets 40] [--grid 5]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.engine.exact import InitialConditions, evaluate_catalogue, follower_trajectories  # noqa: E402
from analysis.engine.tracks import build_track  # noqa: E402
from analysis.measures.comparison import compare_engines  # noqa: E402
from runner.sumo.compare import _sumo_columns  # noqa: E402
from runner.sumo.simulation import run_cutin  # noqa: E402
from sumo_scenarios.files import load_catalogue, load_scenario  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-sets", type=int, default=40)
    parser.add_argument("--grid", type=int, default=5)
    args = parser.parse_args()
    base = load_scenario("aggressive")
    catalogue = load_catalogue().subset(slice(0, args.n_sets))
    values = np.linspace(-5.0, 0.0, args.grid)
    ds, dv = np.meshgrid(values, values, indexing="ij")
    conditions = InitialConditions(20.0, 5.0, 5.0, ds.ravel(), dv.ravel())
    n = len(catalogue) * len(conditions)

    t0 = time.perf_counter()
    sumo = {}
    for m in range(len(catalogue)):
        for g in range(len(conditions)):
            case = replace(conditions.apply(base, g), controller=catalogue.params(m))
            run = run_cutin(case)
            sumo[m, g] = (run.outcome, _sumo_columns(run))
    t_sumo = time.perf_counter() - t0

    t1 = time.perf_counter()
    times = sumo[0, 0][1]["time"].to_numpy()
    follower = follower_trajectories(base, catalogue, conditions, times)
    outcomes = evaluate_catalogue(base, catalogue, conditions)
    cutin_position = np.array(
        [
            build_track(0.0, 20.0 + conditions.cutin_speed_difference[g], base.cutin.accel, -1.0, 5.0).state(
                times
            )[0]
            for g in range(len(conditions))
        ]
    )
    t_analytic = time.perf_counter() - t1

    t2 = time.perf_counter()
    worst = 0.0
    agree = 0
    for (m, g), (outcome, columns) in sumo.items():
        c = catalogue.params(m)
        s0 = conditions.cutin_spacing_deviation[g] + 20.0 * c.time_gap + c.standstill
        spacing_a = s0 + cutin_position[g] - follower[m, g, :, 0]
        fig = compare_engines(
            times, spacing_a, columns["spacing"].to_numpy(), outcomes.outcome(m, g), outcome
        )
        worst = max(worst, fig.max_spacing_difference)
        agree += fig.verdicts_agree
    t_compare = time.perf_counter() - t2
    total = t_sumo + t_analytic + t_compare
    print(f"{n} comparisons at step {base.time.step:g} s in {total:.1f} s (target <= 60 s)")
    print(f"{'part':10s} {'total (s)':>10s} {'per comparison (ms)':>20s}")
    for name, t in (("SUMO", t_sumo), ("analytic", t_analytic), ("figures", t_compare)):
        print(f"{name:10s} {t:10.2f} {1000 * t / n:20.2f}")
    print(f"largest spacing difference {worst:.3f} m; verdicts agree in {agree}/{n}")


if __name__ == "__main__":
    main()
