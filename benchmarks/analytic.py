"""Benchmark of the exact analytic engine on the study's Fig. 6 grid.

121 cut-in conditions (Δs_c and Δv_c each from -5 to 0 in steps of 0.5) × 50
parameter sets × 3 (θ, φ) configurations = 18,150 evaluations per response,
through :func:`analysis.engine.exact.evaluate_configurations` (the kernel table for
θ = 0.3 s is built inside the timed call), against the same cases through a general-purpose DDE route: the
solve_ivp (DOP853) method of steps of ``tests/analysis/dde_reference.py``,
timed on a random sample and scaled per evaluation. Accuracy of both routes is
measured on the sample against the reference at rtol = atol = 1e-13.

Run: ``python benchmarks/analytic.py [--sample 12]``.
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
from analysis.engine.exact import InitialConditions, evaluate_configurations, solve  # noqa: E402
from analysis.engine.tracks import scenario_tracks, timing_of  # noqa: E402
from sumo_scenarios.files import load_catalogue, load_scenario  # noqa: E402
from tests.analysis.dde_reference import solve_reference  # noqa: E402

#: The study's headline delay with no, equal and double anticipation.
CONFIGS = ((0.3, 0.0), (0.3, 0.3), (0.3, 0.6))


def grid() -> InitialConditions:
    ds, dv = np.meshgrid(np.arange(-5.0, 0.01, 0.5), np.arange(-5.0, 0.01, 0.5), indexing="ij")
    return InitialConditions(20.0, 5.0, 5.0, ds.ravel(), dv.ravel())


def reference_route(s, rtol):
    leader, cutin = scenario_tracks(s)
    return solve_reference(
        s.controller, s.follower_speed, leader, cutin, **timing_of(s), rtol=rtol, atol=rtol
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sample", type=int, default=12, help="solve_ivp evaluations per response")
    args = parser.parse_args()
    catalogue = load_catalogue().subset(slice(0, 50))
    conditions = grid()
    base = load_scenario("aggressive")
    rng = np.random.default_rng(0)
    print(
        f"{'response':12s} {'engine (s)':>11s} {'evals':>6s} {'solve_ivp/eval (s)':>19s} "
        f"{'ratio/eval':>10s} {'engine err (m)':>15s} {'solve_ivp err (m)':>18s}"
    )
    for mode in ("linear", "max-braking"):
        scenarios = [
            replace(base, sensing=SensingParams(delay=d, anticipation=p), response=ResponseParams(mode=mode))
            for d, p in CONFIGS
        ]
        t0 = time.perf_counter()
        evaluate_configurations(
            replace(base, response=ResponseParams(mode=mode)),
            catalogue,
            conditions,
            [s.sensing for s in scenarios],
        )
        engine_time = time.perf_counter() - t0
        n_evals = len(scenarios) * len(catalogue) * len(conditions)
        # sample for the general-purpose route and for accuracy
        ref_time = 0.0
        err_engine, err_ivp = 0.0, 0.0
        times = np.linspace(base.time.start, base.time.end, 121)
        for _ in range(args.sample):
            s = scenarios[rng.integers(len(scenarios))]
            m, g = rng.integers(len(catalogue)), rng.integers(len(conditions))
            case = replace(conditions.apply(s, g), controller=catalogue.params(m))
            t1 = time.perf_counter()
            ivp = reference_route(case, 1e-10)
            ivp_pos = np.array([ivp(t)[0] for t in times])
            ref_time += time.perf_counter() - t1
            tight = reference_route(case, 1e-13)
            tight_pos = np.array([tight(t)[0] for t in times])
            err_ivp = max(err_ivp, float(np.abs(ivp_pos - tight_pos).max()))
            err_engine = max(
                err_engine, float(np.abs(solve(case, times).follower_position - tight_pos).max())
            )
        per_ivp = ref_time / args.sample
        per_engine = engine_time / n_evals
        print(
            f"{mode:12s} {engine_time:11.3f} {n_evals:6d} {per_ivp:19.4f} {per_ivp / per_engine:10.0f} "
            f"{err_engine:15.1e} {err_ivp:18.1e}"
        )


if __name__ == "__main__":
    main()
