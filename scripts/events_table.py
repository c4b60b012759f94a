"""Issue 13's acceptance measurements of the cut-in events: the figures of docs/events.md.

SUMO's shipped ``tools/game/ramp.sumocfg`` and the generated corridor
(:func:`sumo_scenarios.corridor.corridor_config`), 30 % of the passenger cars on the
ACC (the example controller), θ = 0.3 s, 600 simulated seconds, step 0.1 s, physical-overlap
collisions; the network profile (``cutin-acc plug``'s default) and the study's law
(``--profile study``). Per run: events, clean events, flags, the replay's minimum-gap
error (clean, modelled: no flag but the laws the replay models, and all), the predictive scores, the accepted gap; whether a second run
with the same seed gives identical events; the time each part takes.

    python scripts/events_table.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


from acc_controller.network_profile import NetworkProfile  # noqa: E402
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams  # noqa: E402
from runner.sumo.events import EventSettings, analyse_run, read_ssm  # noqa: E402
from runner.sumo.plug import run_plugged  # noqa: E402
from sumo_scenarios.corridor import corridor_config  # noqa: E402
from sumo_scenarios.shipped import GAME_DIR  # noqa: E402

RAMP = GAME_DIR / "ramp.sumocfg"
STEP = ["--step-length", "0.1", "--collision.mingap-factor", "0", "--collision.action", "warn"]


def run(config, profile, end, ssm_file=None):
    sensing, response = SensingParams(delay=0.3), ResponseParams()
    ssm = [
        "--device.ssm.probability",
        "1",
        "--device.ssm.measures",
        "TTC DRAC",
        "--device.ssm.file",
        str(ssm_file),
    ]
    t = time.perf_counter()
    result = run_plugged(
        config, vclasses=("passenger",), penetration=0.3, seed=1, profile=profile, params=EXAMPLE_CONTROLLER,
        sensing=sensing, response=response, end=end, sumo_args=STEP + (ssm if ssm_file else []),
    )  # fmt: skip
    wall = time.perf_counter() - t
    summary = {
        "controller": asdict(EXAMPLE_CONTROLLER),
        "sensing": asdict(sensing),
        "response": asdict(response),
        "network_profile": asdict(profile) if profile is not None else None,
        "seed": 1,
        "end_time": result.end_time - 0.1,
    }
    return result, summary, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="120 simulated seconds instead of 600")
    quick = parser.parse_args().quick
    end = 120.0 if quick else 600.0
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        configs = {"ramp.sumocfg": RAMP, "corridor": corridor_config(tmp, end=end)}
        for label, config in configs.items():
            for pname, profile in (("network", NetworkProfile()), ("study", None)):
                ssm_file = Path(tmp) / f"ssm-{label}-{pname}.xml"
                result, summary, sim_wall = run(config, profile, end, ssm_file)
                t = time.perf_counter()
                a = analyse_run(result.states, result.collisions, summary, settings=EventSettings(n_sets=20),
                                ssm=read_ssm(ssm_file))  # fmt: skip
                ana_wall = time.perf_counter() - t
                again, summary2, _ = run(config, profile, end, Path(tmp) / "ssm-again.xml")
                b = analyse_run(again.states, again.collisions, summary2, settings=EventSettings(n_sets=1))
                # the events (extraction and replay) of both runs; the predictions depend on n_sets only
                keep = [c for c in a.events.columns if not c.startswith(("predicted", "sumo_ssm"))]
                same = a.events[keep].equals(b.events[keep])
                v = a.validation
                rows.append((label, pname, v, same, sim_wall, ana_wall))
                print(f"## {label}, {pname} profile: SUMO run {sim_wall:.1f} s, analysis {ana_wall:.1f} s, "
                      f"same seed identical events: {same}", flush=True)  # fmt: skip
                print(json.dumps({k: v[k] for k in ("counts", "replay", "predictive", "sumo_ssm", "distributions")},
                                 default=str, indent=1)[:20000], flush=True)  # fmt: skip
    print("| network | profile | events | clean | replay clean: n, median / 95 % / max (m), ≤ 0.3 m | "
          "replay modelled: n, median / 95 % / max (m), ≤ 0.3 m | replay all: median / 95 % / max (m), ≤ 0.3 m | conflicts / collisions | own set: precision / recall | "
          "P ≥ 0.5: precision / recall | ROC AUC (P) | Spearman | SUMO SSM: logged, TTC<1.5 precision / recall | "
          "accepted gap median (m) | same seed |")  # fmt: skip
    print("|" + "---|" * 15)
    for label, pname, v, same, _, _ in rows:
        rc, ra = v["replay"]["clean"]["min_gap_error_m"], v["replay"]["all"]["min_gap_error_m"]
        rm = v["replay"]["modelled"]["min_gap_error_m"]
        p = v["predictive"]["all"]

        def f(x, d=3):
            return "-" if x is None else f"{x:.{d}f}"

        own, cat = p["own_set_collision_vs_conflict"], p.get("catalogue_vs_conflict", {})
        print(f"| {label} | {pname} | {v['counts']['events']} | {v['counts']['clean']} | "
              f"{rc['n']}, {f(rc['median'])} / {f(rc['p95'])} / {f(rc['max'])}, {f(rc['share_within_0.3_m'], 2)} | "
              f"{rm['n']}, {f(rm['median'])} / {f(rm['p95'])} / {f(rm['max'])}, {f(rm['share_within_0.3_m'], 2)} | "
              f"{f(ra['median'])} / {f(ra['p95'])} / {f(ra['max'])}, {f(ra['share_within_0.3_m'], 2)} | "
              f"{p['observed_conflicts']} / {p['observed_collisions']} | {f(own['precision'], 2)} / {f(own['recall'], 2)} | "
              f"{f(cat.get('precision'), 2)} / {f(cat.get('recall'), 2)} | {f(p.get('roc_auc_probability_vs_conflict'))} | "
              f"{f(p.get('spearman_mean_inverse_ttc_vs_observed_inverse_min_ttc'))} | "
              f"{v['sumo_ssm']['all']['logged']}, {f(v['sumo_ssm']['all']['ttc_below_threshold_vs_conflict']['precision'], 2)} / "
              f"{f(v['sumo_ssm']['all']['ttc_below_threshold_vs_conflict']['recall'], 2)} | "
              f"{f(v['distributions']['accepted_gap_m']['0.5'], 1)} | {same} |")  # fmt: skip


if __name__ == "__main__":
    main()
