"""String stability in traffic: the example set and its ka = 0 variant on the benchmark's corridor.

The example set's acceleration feedback (``ka = -1.31``) and actuation lag make it string
unstable (peak ``|G(jω)|`` above 1, :mod:`analysis.spectrum.string_stability`); the same set with
``ka = 0`` is string stable at θ = 0 with the same time gap and standstill spacing. Prints the
peak gain of both sets at θ = 0 and 0.3 s, then per run on the traffic benchmark's corridor (6,000
vehicles/h offered, every passenger car controlled, step 0.1 s; then SUMO's shipped ``ramp.sumocfg``,
400 s, without the stop-line columns): SUMO alone, SUMO's own ACC model,
and the network ACC with each set at θ = 0 and 0.3 s: arrivals, vehicles waiting over 60 s, teleports,
collisions, and the discharge of the signal at D: vehicles over its stop line after the first
300 s and their median headway (s) when within 4 s of the one before (a queue discharging).

    python scripts/string_stability_traffic.py [--end S]      # about 10 minutes at 1,200 s
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acc_controller.network_profile import NetworkProfile  # noqa: E402
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams  # noqa: E402
from analysis.spectrum.string_stability import string_stability  # noqa: E402
from runner.sumo.plug import run_plugged  # noqa: E402
from sumo_scenarios.corridor import SATURATED_FLOWS, corridor_config  # noqa: E402
from sumo_scenarios.shipped import GAME_DIR  # noqa: E402

STEP = ["--step-length", "0.1", "--collision.mingap-factor", "0", "--collision.action", "warn", "--no-warnings"]  # fmt: skip
STRING_STABLE = dataclasses.replace(EXAMPLE_CONTROLLER, ka=0.0)
#: The signal's approach lanes and the stop-line loops' position (m from the lane's end).
STOP_LINE_LANES = ("CD_0", "CD_1")
#: Headways (s) up to this count as a queue discharging; warm-up (s) left out.
DISCHARGE_HEADWAY_S, WARM_UP_S = 4.0, 300.0


def with_stop_line_loops(config: Path) -> Path:
    """Add instant induction loops 1 m before the signal's stop line to the configuration's inputs."""
    loops = config.parent / "stop_line.add.xml"
    out = config.parent / "stop_line.xml"
    loops.write_text(
        "<additional>\n"
        + "".join(
            f'    <instantInductionLoop id="{lane}" lane="{lane}" pos="-1" file="{out}"/>\n'
            for lane in STOP_LINE_LANES
        )
        + "</additional>\n"
    )
    tree = ET.parse(config)
    ET.SubElement(tree.getroot().find("input"), "additional-files", value=str(loops))
    tree.write(config)
    return out


def discharge(loop_output: Path) -> tuple[int, float]:
    """Vehicles over the stop line after the warm-up, and their median discharge headway (s)."""
    crossings: dict[str, list[float]] = {lane: [] for lane in STOP_LINE_LANES}
    for event in ET.parse(loop_output).getroot():
        if event.get("state") == "enter" and float(event.get("time")) > WARM_UP_S:
            crossings[event.get("id")].append(float(event.get("time")))
    headways = np.concatenate([np.diff(np.sort(t)) for t in crossings.values()])
    queued = headways[headways <= DISCHARGE_HEADWAY_S]
    return sum(len(t) for t in crossings.values()), float(np.median(queued)) if queued.size else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--end", type=float, default=1200.0, help="simulated seconds (default 1200)")
    args = parser.parse_args()
    print("| set | θ (s) | peak abs G(jω) | at period (s) | growth over 10 vehicles |")
    print("|---|---|---|---|---|")
    for name, params in (("example", EXAMPLE_CONTROLLER), ("ka = 0", STRING_STABLE)):
        for delay in (0.0, 0.3):
            s = string_stability(params, delay)
            period = f"{s.peak_period_s:.1f}" if s.peak_frequency > 0 else "-"
            print(f"| {name} | {delay} | {s.peak_gain:.4f} | {period} | {s.amplification(10):.2f} |")
    print()
    print("| run | arrived | waiting >60 s (at the road) | teleports | collisions | over the stop line | "
          "median discharge headway (s) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    runs = (
        ("SUMO alone", "sumo", EXAMPLE_CONTROLLER, 0.0),
        ("SUMO's ACC", "sumo-acc", EXAMPLE_CONTROLLER, 0.0),
        ("plugin, example set, θ = 0", "plugin", EXAMPLE_CONTROLLER, 0.0),
        ("plugin, example set, θ = 0.3 s", "plugin", EXAMPLE_CONTROLLER, 0.3),
        ("plugin, ka = 0, θ = 0", "plugin", STRING_STABLE, 0.0),
        ("plugin, ka = 0, θ = 0.3 s", "plugin", STRING_STABLE, 0.3),
    )
    for network in ("corridor", "ramp.sumocfg"):
        for name, driver, params, delay in runs:
            with tempfile.TemporaryDirectory() as tmp:
                if network == "corridor":
                    config = corridor_config(tmp, end=args.end, **SATURATED_FLOWS)
                    loop_output, end = with_stop_line_loops(config), args.end
                else:
                    config, loop_output, end = GAME_DIR / "ramp.sumocfg", None, None
                result = run_plugged(
                    config, vclasses=("passenger",), penetration=1.0, seed=1, profile=NetworkProfile(),
                    params=params, sensing=SensingParams(delay=delay), response=ResponseParams(),
                    end=end, sumo_args=STEP, record_every=10, driver=driver,
                )  # fmt: skip
                crossed, headway = discharge(loop_output) if loop_output else ("-", "-")
            t = result.traffic
            headway = headway if isinstance(headway, str) else f"{headway:.2f}"
            print(f"| {network}: {name} | {t['arrived']} | {t['stuck']} ({t['stuck_at_road']}) | {t['teleported']} | "
                  f"{len(result.collisions)} | {crossed} | {headway} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
