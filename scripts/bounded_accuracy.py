"""The bounded law's exact solver against solve_ivp with events, on random catalogue sets.

Usage: ``python scripts/bounded_accuracy.py [N_SETS] [SEED]`` (defaults 40 and 13).
For each of N seeded catalogue sets, the aggressive cut-in with φ = 0.3 s and
the ISO 15622 bounds (-3.5, +2.0) m/s², both responses: the largest position,
speed and acceleration differences over 1,201 times, and which bounds were hit.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acc_controller.catalogue import ParameterCatalogue  # noqa: E402
from analysis.engine.bounded import solve_bounded  # noqa: E402
from analysis.engine.tracks import scenario_tracks, timing_of  # noqa: E402
from sumo_scenarios.files import load_catalogue, load_scenario  # noqa: E402
from tests.analysis.bounded_reference import solve_bounded_reference  # noqa: E402

ISO = (-3.5, 2.0)


def main(n_sets: int = 40, seed: int = 13) -> None:
    catalogue = load_catalogue()
    chosen = np.random.default_rng(seed).choice(len(catalogue), n_sets, replace=False)
    base = load_scenario("aggressive", {"sensing.anticipation": 0.3})
    for mode in ("linear", "max-braking"):
        errors, both, seconds = [], 0, 0.0
        for m in chosen:
            s = replace(base, controller=catalogue.params(int(m)))
            leader, cutin = scenario_tracks(s)
            timing = {**timing_of(s), "mode": mode}
            t0 = time.perf_counter()
            sol = solve_bounded(
                ParameterCatalogue.from_params(s.controller), s.follower_speed, leader, cutin, **timing,
                demand_bounds=ISO,
            )  # fmt: skip
            seconds += time.perf_counter() - t0
            ref = solve_bounded_reference(
                s.controller, s.follower_speed, leader, cutin, **timing, demand_bounds=ISO
            )
            times = np.linspace(s.time.start, s.time.end, 1201)
            err = np.abs(sol.follower_on(times) - np.array([ref(t) for t in times])).max(axis=0)
            errors.append(err)
            kinds = {seg.kind for seg in sol.segments}
            both += ("high" in kinds) and ("low" in kinds or mode == "max-braking")
        e = np.array(errors)
        print(
            f"{mode:12s} sets {n_sets}, both bounds hit in {both}; max |Δp| {e[:, 0].max():.2e} m "
            f"(median {np.median(e[:, 0]):.2e}), max |Δv| {e[:, 1].max():.2e} m/s, "
            f"max |Δa| {e[:, 2].max():.2e} m/s²; solver {1e3 * seconds / n_sets:.0f} ms per set"
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("n_sets", nargs="?", type=int, default=40, help="catalogue sets (default 40)")
    parser.add_argument("seed", nargs="?", type=int, default=13, help="seed of the draw (default 13)")
    args = parser.parse_args()
    main(args.n_sets, args.seed)
