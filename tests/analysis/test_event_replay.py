"""Replay of recorded cut-ins (analysis.traffic.event_replay).

Reference: "recorded" states written from the exact engine's solution of the study's
aggressive cut-in (``analysis.engine.exact.solve``, a method of steps with matrix exponentials
that shares no code with ``analysis.engine.replay``), sampled every 0.1 s with positions in
SUMO's Euler scheme; the replay driven by those records must give back their minimum
gap (in Euler positions) and the exact engine's (in exact positions). And a follower that did not react at all
(recorded at constant speed) must be replayed as braking, i.e. with a larger gap.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from acc_controller.validation import ParameterError
from analysis.engine.exact import solve
from analysis.traffic.event_replay import replay_events
from analysis.traffic.events import extract_events
from sumo_scenarios.files import load_scenario

T0 = 20.0  # SUMO time of the cut-in
P = {"ks": 0.26, "kv": 0.71, "ka": -1.31, "time_gap": 1.18, "standstill": 7.64, "lag": 0.37}


def recorded(scenario):
    """States of the follower on 0.1 s samples from 3 s before the cut-in to the horizon.

    Speeds and accelerations are the exact solution's at the samples; positions are
    integrated from the sampled speeds as SUMO integrates them (Euler,
    ``x_k = x_{k-1} + v_k·h``), so that the records are consistent as SUMO's are.
    """
    h = 0.1
    times = np.round(np.arange(-3.0, scenario.time.end + 1e-9, h), 1)
    inside = times >= scenario.time.start - 1e-9
    sol = solve(scenario, times[inside])
    v0 = scenario.follower_speed
    n_before = int((~inside).sum())
    v_f = np.concatenate([np.full(n_before, v0), sol.follower_speed])
    a_f = np.concatenate([np.zeros(n_before), sol.follower_accel])
    v_l = np.full(times.size, v0 + scenario.leader.speed_difference)
    v_c = np.concatenate([np.full(n_before, v0 + scenario.cutin.speed_difference), sol.cutin_speed])

    def euler(v, at_start):
        x = np.concatenate([[0.0], h * np.cumsum(v[1:])])
        return x - x[n_before] + at_start  # position at t^l (index n_before) given

    p_f = euler(v_f, 0.0)
    p_l = euler(v_l, scenario.initial_spacing("leader"))
    p_c = euler(v_c, scenario.initial_spacing("cutin"))
    cut = times >= -1e-9
    return pd.DataFrame(
        {
            "time": np.round(times + T0, 1),
            "vehicle": "f",
            "speed_mps": v_f,
            "accel_mps2": a_f,
            "lane": "e_0",
            "target": np.where(cut, "c", "l"),
            "spacing_m": np.where(cut, p_c, p_l) - p_f,
            "target_speed_mps": np.where(cut, v_c, v_l),
            "law": "gap",
            "road_set": "",
            "set_speed_mps": np.inf,
        }
    )


@pytest.mark.parametrize("mode", ["linear", "max-braking"])
def test_the_replay_gives_back_the_exact_engines_minimum_gap(mode):
    scenario = load_scenario("aggressive", {"sensing.delay": 0.3, "response.mode": mode,
                                            "response.max_braking": -4.0})  # fmt: skip
    states = recorded(scenario)
    ev, win = extract_events(states, pd.DataFrame([P], index=["f"]), windows=True)
    assert len(ev) == 1 and bool(ev.clean[0])
    out = replay_events(ev, win, delay=0.3, max_braking=-4.0 if mode == "max-braking" else None)
    assert bool(out.replayed[0])
    assert out.replay_min_gap[0] == pytest.approx(ev.observed_min_gap[0], abs=2e-3)
    # in exact positions: the exact engine's gap on the same samples (t >= 0)
    grid = np.round(np.arange(0.0, scenario.time.end + 1e-9, 0.1), 1)
    assert out.replay_min_gap_exact[0] == pytest.approx(solve(scenario, grid).gap.min(), abs=2e-3)
    assert bool(out.replay_collision[0]) == bool(ev.observed_min_gap[0] <= 0)


def test_a_follower_that_did_not_brake_is_replayed_braking():
    scenario = load_scenario("aggressive", {"sensing.delay": 0.3})
    states = recorded(scenario)
    states["speed_mps"] = scenario.follower_speed
    states["accel_mps2"] = 0.0
    ev, win = extract_events(states, pd.DataFrame([P], index=["f"]), windows=True)
    out = replay_events(ev, win, delay=0.3)
    assert out.replay_min_gap[0] > ev.observed_min_gap[0] + 1.0


def test_a_delay_off_the_grid_is_refused():
    scenario = load_scenario("aggressive", {"sensing.delay": 0.3})
    ev, win = extract_events(recorded(scenario), pd.DataFrame([P], index=["f"]), windows=True)
    with pytest.raises(ParameterError, match="whole number"):
        replay_events(ev, win, delay=0.25)
    with pytest.raises(ParameterError, match="whole number"):
        replay_events(ev, win, delay=0.0)
