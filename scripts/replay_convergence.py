"""Step-size convergence of the replay error on network runs (issue 13): the figures of docs/events.md.

SUMO's shipped ``ramp.sumocfg``, 30 % of the passenger cars on the ACC (example controller,
seed 1), θ = 0.3 s, 400 simulated seconds, at steps 0.1, 0.05 and 0.02 s, with the study's law
(``--profile study``, whose events the replay models) and with the network profile. Per step:
events, the events the replay models (``replay_modelled``: no flag but the laws the replay
models: bound, speed control, and with the network profile its collision avoidance), and the
minimum-gap error |replay − observed| of those (median, 95 %, max, share within 0.3 m); the observed order between
consecutive steps from the medians, log(e₁/e₂)/log(h₁/h₂). The traffic differs from step to
step (SUMO's own models change with it), so each step has its own events.

    python scripts/replay_convergence.py [--end S]
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


from acc_controller.network_profile import NetworkProfile  # noqa: E402
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams  # noqa: E402
from runner.sumo.events import EventSettings, analyse_run  # noqa: E402
from runner.sumo.plug import run_plugged  # noqa: E402
from sumo_scenarios.shipped import GAME_DIR  # noqa: E402

RAMP = GAME_DIR / "ramp.sumocfg"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--end", type=float, default=400.0)
    args = parser.parse_args()
    sensing, response = SensingParams(delay=0.3), ResponseParams()
    print(
        "| profile | step (s) | events | modelled | replay error median / 95 % / max (m), ≤ 0.3 m "
        "| observed order (medians) |"
    )
    print("|---|---|---|---|---|---|")
    for pname, profile in (("study", None), ("network", NetworkProfile())):
        previous = None
        for step in (0.1, 0.05, 0.02):
            sumo_args = [
                "--step-length",
                str(step),
                "--collision.mingap-factor",
                "0",
                "--collision.action",
                "warn",
            ]
            result = run_plugged(
                RAMP, vclasses=("passenger",), penetration=0.3, seed=1, profile=profile,
                params=EXAMPLE_CONTROLLER, sensing=sensing, response=response, end=args.end,
                sumo_args=sumo_args, record_neighbours=True,
            )  # fmt: skip
            summary = {
                "controller": asdict(EXAMPLE_CONTROLLER),
                "sensing": asdict(sensing),
                "response": asdict(response),
                "network_profile": asdict(profile) if profile is not None else None,
                "seed": 1,
                "end_time": result.end_time - step,
            }
            analysis = analyse_run(result.states, result.collisions, summary,
                                   settings=EventSettings(n_sets=1), neighbours=result.neighbours)  # fmt: skip
            v = analysis.validation
            modelled = v["replay"]["modelled"]["min_gap_error_m"]
            median, worst = modelled["median"], modelled["max"]
            order = "-"
            if previous is not None and median and previous[1]:
                order = f"{math.log(previous[1] / median) / math.log(previous[0] / step):.2f}"
            spread = (
                "-"
                if median is None
                else f"{median:.4f} / {modelled['p95']:.4f} / {worst:.4f}, {modelled['share_within_0.3_m']:.2f}"
            )
            cells = (pname, step, v["counts"]["events"], modelled["n"], spread, order)
            print("| " + " | ".join(str(c) for c in cells) + " |", flush=True)
            previous = (step, median)


if __name__ == "__main__":
    main()
