"""Benchmark of the cut-in events: extraction and both predictions for about 1,000 events.

The states of two real plug runs (SUMO's shipped ``tools/game/ramp.sumocfg`` and the
generated corridor, 30 % on the network ACC, θ = 0.3 s, 600 s at step 0.1 s: about 170
events) are copied with renamed vehicles until they hold at least ``--events`` events
(the same traffic, so the mix of cases is the runs'); then timed, each part on its own:
extraction with the windows (:func:`analysis.traffic.events.extract_events`), the replay (a)
(:func:`analysis.traffic.event_replay.replay_events`), and the prediction (b) with the follower's
set and over ``--n-sets`` catalogue sets (:func:`analysis.traffic.event_predictions.predict_events`).
Prints each part's time and share, and how many catalogue cases needed the exact
engine's event solver (a follower that comes to a standstill) and the time they take.

Run: ``python benchmarks/events.py [--events 1000] [--n-sets 20]`` (target: ≤ 5 s for all parts).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


from acc_controller.network_profile import NetworkProfile  # noqa: E402
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams  # noqa: E402
from analysis.engine.exact import evaluate_catalogue  # noqa: E402
from analysis.traffic.event_predictions import event_conditions, predict_events, prediction_scenario  # noqa: E402
from analysis.traffic.event_replay import replay_events  # noqa: E402
from analysis.traffic.events import extract_events  # noqa: E402
from runner.sumo.events import _sample, follower_parameters  # noqa: E402
from runner.sumo.plug import run_plugged  # noqa: E402
from sumo_scenarios.corridor import corridor_config  # noqa: E402
from sumo_scenarios.files import load_catalogue  # noqa: E402
from sumo_scenarios.shipped import GAME_DIR  # noqa: E402

STEP = ["--step-length", "0.1", "--collision.mingap-factor", "0", "--collision.action", "warn"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--events", type=int, default=1000)
    ap.add_argument("--n-sets", type=int, default=20)
    args = ap.parse_args()
    profile = NetworkProfile()
    sensing, response = SensingParams(delay=0.3), ResponseParams()
    parts = []
    with tempfile.TemporaryDirectory() as tmp:
        for config in (
            GAME_DIR / "ramp.sumocfg",
            corridor_config(tmp, end=600.0),
        ):
            r = run_plugged(config, vclasses=("passenger",), penetration=0.3, seed=1, profile=profile,
                            params=EXAMPLE_CONTROLLER, sensing=sensing, response=response, end=600.0,
                            sumo_args=STEP)  # fmt: skip
            parts.append(r.states.assign(vehicle=r.states.vehicle.astype(str) + f"@{len(parts)}",
                                         target=np.where(r.states.target.astype(str) == "", "",
                                                         r.states.target.astype(str) + f"@{len(parts)}")))  # fmt: skip
    base = pd.concat(parts, ignore_index=True)
    params = follower_parameters({"controller": asdict(EXAMPLE_CONTROLLER)}, pd.unique(base.vehicle))
    n_base = len(extract_events(base, params))
    copies = int(np.ceil(args.events / n_base))
    states = pd.concat(
        [base.assign(vehicle=base.vehicle + f"#{k}", target=np.where(base.target == "", "", base.target + f"#{k}"))
         for k in range(copies)], ignore_index=True)  # fmt: skip
    params = follower_parameters({"controller": asdict(EXAMPLE_CONTROLLER)}, pd.unique(states.vehicle))
    catalogue = _sample(load_catalogue(), args.n_sets, 0)
    scenario = prediction_scenario(sensing, response)
    times = {}
    t = time.perf_counter()
    events, windows = extract_events(states, params, windows=True)
    times["extraction"] = time.perf_counter() - t
    t = time.perf_counter()
    replay_events(events, windows, delay=0.3, demand_bounds=(profile.min_accel, profile.max_accel),
                  avoidance_spacing=profile.avoidance_spacing)  # fmt: skip
    times["replay (a)"] = time.perf_counter() - t
    t = time.perf_counter()
    predict_events(events, scenario, None)
    times["prediction (b), follower's set"] = time.perf_counter() - t
    t = time.perf_counter()
    predict_events(events, scenario, catalogue)
    times[f"prediction (b), follower's set and {len(catalogue)} catalogue sets"] = time.perf_counter() - t
    conditions, _ = event_conditions(events)
    slow = int(evaluate_catalogue(scenario, catalogue, conditions).used_events.sum())
    t = time.perf_counter()
    with cProfile.Profile() as profiler:
        evaluate_catalogue(scenario, catalogue, conditions)
    profiled = time.perf_counter() - t
    stats = pstats.Stats(profiler).stats
    solver = sum(v[3] for k, v in stats.items() if k[2] == "_solve_event_cases")
    total = times["extraction"] + times["replay (a)"] + list(times.values())[-1]
    print(f"{len(events)} events ({copies} copies of {n_base}) from {len(states):,} state rows")
    for name, value in times.items():
        print(f"  {name:<60} {value:7.2f} s")
    print(f"  {'total: extraction + replay + prediction with the catalogue':<60} {total:7.2f} s")
    for name in ("extraction", "replay (a)", list(times)[-1]):
        print(f"  share of {name:<51} {100 * times[name] / total:6.1f} %")
    print(f"  catalogue cases on the exact engine's event solver (standstill): {slow} of "
          f"{len(catalogue) * len(conditions)}, {100 * solver / profiled:.0f} % of the catalogue "
          f"prediction's time (profiled)")  # fmt: skip


if __name__ == "__main__":
    main()
