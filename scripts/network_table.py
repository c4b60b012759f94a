"""The network profile on SUMO's shipped scenarios and the generated corridor: the README's table.

SUMO's shipped ``ramp.sumocfg`` and ``fkk_in.sumocfg``, a configuration written here around the
shipped ``highway/`` network and routes, and the generated corridor. For each configuration: SUMO alone, then the network ACC at penetration 0.3 and 1.0 and
θ = 0 and 0.3 s (the example controller, step 0.1 s, collisions as physical overlap).

    python scripts/network_table.py              # all four networks (about 30 minutes)
    python scripts/network_table.py ramp highway # only the networks whose label contains a word
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acc_controller.network_profile import NetworkProfile  # noqa: E402
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams  # noqa: E402
from runner.sumo.plug import run_plugged  # noqa: E402
from sumo_scenarios.corridor import corridor_config  # noqa: E402
from sumo_scenarios.shipped import GAME_DIR, shipped_highway_config  # noqa: E402

STEP = ["--step-length", "0.1", "--collision.mingap-factor", "0", "--collision.action", "warn"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "only", nargs="*", help="run only the networks whose label contains one of these words"
    )
    only = parser.parse_args().only
    with tempfile.TemporaryDirectory() as tmp:
        highway = shipped_highway_config(tmp, end=300.0)
        configs = {
            "ramp.sumocfg (400 s)": (GAME_DIR / "ramp.sumocfg", None),
            "highway/ (Bremen motorway and on-ramp, 7,500 + 600 veh/h, 300 s)": (highway, None),
            "fkk_in.sumocfg (Ingolstadt, traffic lights, 180 s)": (GAME_DIR / "fkk_in.sumocfg", None),
            "corridor (generated, 600 s)": (corridor_config(tmp, end=600.0), None),
        }
        print("| network | run | arrived | collisions (rear/victim/junction/lateral) | emerg. stops | "
              "teleports | waiting >60 s (at the road) | mean travel (s) | ACC law share | take-over vehicle-steps | "
              "yield vehicle-steps | max speed over set (m/s) |")  # fmt: skip
        print("|" + "---|" * 12)
        for label, (config, end) in configs.items():
            if only and not any(word in label for word in only):
                continue
            runs = [("SUMO alone", None, 0.0)] + [
                (f"P={p:g}, θ={d:g}", p, d) for p in (0.3, 1.0) for d in (0.0, 0.3)
            ]
            for name, pen, delay in runs:
                result = run_plugged(
                    config, vclasses=("passenger",), penetration=pen or 1.0, seed=1, profile=NetworkProfile(),
                    params=EXAMPLE_CONTROLLER, sensing=SensingParams(delay=delay), response=ResponseParams(),
                    end=end, sumo_args=STEP, driver="plugin" if pen is not None else "sumo",
                )  # fmt: skip
                t, c = result.traffic, result.collisions
                roles = "/".join(
                    str(int((c.acc_role == r).sum())) for r in ("rear", "victim", "junction", "lateral")
                )
                share = t.get("acc_law_share")
                over = (
                    (result.states.speed_mps - result.states.set_speed_mps).max()
                    if len(result.states)
                    else None
                )
                print(f"| {label} | {name} | {t['arrived']} | {len(c)} ({roles}) | {t['emergency_stops']} | "
                      f"{t['teleported']} | {t['stuck']} ({t['stuck_at_road']}) | {t['mean_travel_time_s']:.1f} | "
                      f"{'-' if share is None else f'{share:.3f}'} | {t.get('takeover_vehicle_steps', '-')} | "
                      f"{t.get('yield_vehicle_steps', '-')} | {'-' if over is None else f'{over:.3f}'} |",
                      flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
