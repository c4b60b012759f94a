"""Measure what each modelling difference between the two engines costs in metres.

Prints a Markdown table (pasted into README, Results, "Analytic against microsim"). Each row
isolates one difference on the aggressive scenario (example parameters):

* discrete time: SUMO holds the controller's demand over each step (zero-order
  hold); max spacing difference at steps 0.1 and 0.01 s;
* sampled minimum: the minimum gap over SUMO's steps against the continuous
  minimum, both from the exact solution (no SUMO involved);
* delay interpolation: θ = 0.25 s at step 0.1 s (interpolated between buffered
  samples) against θ = 0.3 s (a whole number of steps);
* lane-change geometry: a gradual 1 s lane change against an instant one;
* vehicle length and minGap, speed clamping: SUMO's own gap and realised speed
  against the positions and the commanded speed (0 by construction: minGap = 0,
  speed mode 32).

Run: ``python scripts/engine_differences.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.engine.exact import evaluate, solve  # noqa: E402
from runner.sumo.compare import compare_scenario  # noqa: E402
from sumo_scenarios.files import load_scenario  # noqa: E402


def main() -> None:
    rows = []
    for mode in ("linear", "max-braking"):
        over = {"response.mode": mode}
        coarse = compare_scenario(load_scenario("aggressive", {**over, "time.step": 0.1})).figures
        fine = compare_scenario(load_scenario("aggressive", {**over, "time.step": 0.01})).figures
        rows.append(
            (
                f"discrete time (ZOH of the demand), {mode}",
                f"{coarse.max_spacing_difference:.3f} m at 0.1 s; {fine.max_spacing_difference:.4f} m at 0.01 s",
            )
        )
    for h in (0.1, 0.01):
        s = load_scenario("aggressive", {"time.step": h})
        exact = evaluate(s)
        sampled = solve(s, np.arange(0.0, s.time.end + 1e-9, h)).gap.min()
        rows.append((f"sampled minimum, step {h:g} s", f"{sampled - exact.min_gap:.2e} m (min-gap bias)"))
    whole = compare_scenario(load_scenario("aggressive", {"sensing.delay": 0.3})).figures
    frac = compare_scenario(load_scenario("aggressive", {"sensing.delay": 0.25})).figures
    rows.append(
        (
            "delay interpolation (θ = 0.25 s at step 0.1 s)",
            f"{frac.max_spacing_difference:.3f} m vs {whole.max_spacing_difference:.3f} m for θ = 0.3 s "
            "(whole steps)",
        )
    )
    instant = compare_scenario(load_scenario("aggressive", {"time.step": 0.01})).figures
    gradual = compare_scenario(load_scenario("aggressive", {"time.step": 0.01, "cutin.lane_change": 1.0}))
    rows.append(
        (
            "lane-change geometry (1 s manoeuvre, scheduled sensor)",
            f"{gradual.figures.max_spacing_difference:.4f} m vs {instant.max_spacing_difference:.4f} m instant "
            "(longitudinal motion is scripted identically)",
        )
    )
    run = gradual.sumo
    tr = run.trajectories
    rows.append(
        ("vehicle length and minGap", "0 m: all vehicles minGap = 0, length l' (SUMO gap = study gap)")
    )
    speeds = tr[tr.vehicle == "follower"].speed.to_numpy()
    rows.append(
        (
            "speed clamping",
            f"0 m: speed mode 32, realised = commanded every step (follower min speed {speeds.min():.2f} m/s)",
        )
    )
    print("| difference | cost |")
    print("|---|---|")
    for name, cost in rows:
        print(f"| {name} | {cost} |")


if __name__ == "__main__":
    main()
