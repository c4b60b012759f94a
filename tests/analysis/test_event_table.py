"""Cut-in events from recorded states (analysis.traffic.events).

References: hand-built state tables whose kinematics are closed forms (constant speeds,
constant accelerations, SUMO's Euler positions ``x_k = x_{k-1} + v_k·h``), so every
expected number is computed here from the scenario's definition, not by the module.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from acc_controller.validation import ParameterError
from analysis.traffic.events import EVENT_COLUMNS, FLAGS, extract_events, recording_step

H = 0.1
P = {"ks": 0.26, "kv": 0.71, "ka": -1.31, "time_gap": 1.18, "standstill": 7.64, "lag": 0.37}


def params(*vehicles):
    return pd.DataFrame([P] * len(vehicles), index=list(vehicles))


def follower_states(t, **columns):
    base = {
        "time": t,
        "vehicle": "f",
        "speed_mps": 30.0,
        "accel_mps2": 0.0,
        "lane": "e_0",
        "target": "l",
        "spacing_m": 60.0,
        "target_speed_mps": 30.0,
        "law": "gap",
        "road_set": "",
        "set_speed_mps": np.inf,
    }
    base.update(columns)
    return pd.DataFrame(base)


def simple_cutin(t_cut=3.0, t_end=10.0, gap0=20.0, v_c=25.0, **extra):
    t = np.round(np.arange(0.0, t_end + 1e-9, H), 1)
    cut = t >= t_cut - 1e-9
    cols = {
        "target": np.where(cut, "c", "l"),
        "spacing_m": np.where(cut, gap0 + 3.0 - (30.0 - v_c) * (t - t_cut), 60.0),
        "target_speed_mps": np.where(cut, v_c, 30.0),
    }
    cols.update(extra)
    return follower_states(t, **cols)


def test_one_cutin_with_its_initial_state_and_outcome():
    ev = extract_events(simple_cutin(), params("f"))
    assert len(ev) == 1
    e = ev.iloc[0]
    assert (e.follower, e.cutin_vehicle, e.previous_vehicle) == ("f", "c", "l")
    assert e.time == pytest.approx(3.0) and e.time_start == pytest.approx(2.0)
    desired = 30.0 * P["time_gap"] + P["standstill"]
    # at t^l the cut-in vehicle (constant 25 m/s) was 5 m further ahead relative to f: 23 + 5 = 28 m
    assert e.cutin_spacing == pytest.approx(28.0, abs=1e-9)
    assert e.cutin_spacing_deviation == pytest.approx(28.0 - desired, abs=1e-9)
    assert e.cutin_speed_difference == pytest.approx(-5.0)
    assert e.leader_spacing_deviation == pytest.approx(60.0 - desired)
    assert e.leader_speed_difference == pytest.approx(0.0)
    assert e.accepted_gap == pytest.approx(20.0)
    # closing at 5 m/s over 5 s: min gap 20 - 25 = -5 m at the window's end, collision by the gap
    assert e.observed_min_gap == pytest.approx(-5.0, abs=1e-9)
    assert e.observed_min_ttc == 0.0
    assert bool(e.observed_collision)
    assert e.cutin_state_source == "constant-speed"
    assert bool(e.clean)
    assert list(ev.columns[: len(EVENT_COLUMNS)]) == list(EVENT_COLUMNS)


def test_ttc_is_gap_over_closing_speed():
    ev = extract_events(simple_cutin(gap0=40.0, v_c=28.0), params("f"))
    # gap 40 - 2·t: smallest TTC at the end of the window, (40 - 10)/2 = 15 s
    assert ev.observed_min_ttc[0] == pytest.approx(15.0, rel=1e-9)
    assert ev.observed_min_gap[0] == pytest.approx(30.0, abs=1e-9)


def test_a_recorded_cutin_vehicle_gives_its_own_state_at_tl():
    # c is controlled too and accelerates at 1 m/s² from 20 m/s until the cut-in at 3 s;
    # Euler positions: x_c(t0) - x_c(t^l) = h·Σ v_k over the 10 steps after t^l.
    t = np.round(np.arange(0.0, 10.0 + 1e-9, H), 1)
    v_c = np.where(t < 3.0, 20.0 + 1.0 * t, 23.0)
    f = simple_cutin(v_c=23.0)
    f.loc[f.time >= 3.0 - 1e-9, "target_speed_mps"] = 23.0
    c = follower_states(t, vehicle="c", speed_mps=v_c, target="x", spacing_m=100.0, lane="e_1")
    ev = extract_events(pd.concat([f, c]), params("f", "c"))
    e = ev.iloc[0]
    k = (t > 2.0 + 1e-9) & (t <= 3.0 + 1e-9)
    disp_c = H * v_c[k].sum()
    assert e.cutin_state_source == "recorded"
    assert e.cutin_spacing == pytest.approx(23.0 - disp_c + 30.0 * 1.0, abs=1e-9)
    assert e.cutin_speed_difference == pytest.approx(22.0 - 30.0, abs=1e-9)


def test_the_followers_own_lane_change_is_no_cutin_but_a_new_edge_is_no_lane_change():
    changed = simple_cutin()
    changed.loc[changed.time >= 3.0 - 1e-9, "lane"] = "e_1"
    assert len(extract_events(changed, params("f"))) == 0
    new_edge = simple_cutin()
    new_edge.loc[new_edge.time >= 3.0 - 1e-9, "lane"] = "g_0"
    assert len(extract_events(new_edge, params("f"))) == 1


def test_a_farther_new_vehicle_is_no_cutin():
    states = simple_cutin(gap0=80.0, v_c=30.0)
    assert len(extract_events(states, params("f"))) == 0


@pytest.mark.parametrize(
    "change, flag",
    [
        (lambda s: s.assign(law=np.where((s.time > 4.0) & (s.time < 4.5), "bound", "gap")), "bound"),
        (lambda s: s.assign(law=np.where(s.time.between(2.5, 2.6), "cruise", "gap")), "speed_control"),
        (lambda s: s.assign(law=np.where(s.time.between(3.5, 3.6), "avoid", "gap")), "avoidance"),
        (lambda s: s.assign(road_set=np.where(s.time.between(5.0, 5.1), "junction", "")), "road"),
        (lambda s: s.assign(target=np.where(s.time.between(2.5, 2.95), "m", s.target)), "leader_changed"),
        (lambda s: s.assign(target=np.where(s.time.between(1.5, 1.75), "m", s.target)), "leader_changed"),
        (lambda s: s[s.time <= 6.0], "truncated"),
        (lambda s: s[s.time >= 1.5], "truncated"),  # the delay line's 1 s history before t^l is missing
        (lambda s: s.assign(lane=np.where(s.time >= 5.0, "e_1", "e_0")), "follower_left"),
        (lambda s: s.assign(target=np.where(s.time >= 5.0, "", s.target)), "cutin_left"),
        (lambda s: s.assign(law=np.where(s.time.between(3.5, 3.6), "takeover", "gap")), "other_law"),
        # the follower yields to the cut-in vehicle from its first reading, before its lane change
        (lambda s: s.assign(yielding=s.time.between(2.95, 3.45)), "yielded"),
    ],
)
def test_flags_name_what_breaks_the_studys_assumptions(change, flag):
    states = change(simple_cutin())
    ev = extract_events(states, params("f"), end_time=float(states.time.max()))
    assert len(ev) == 1
    raised = [f for f in FLAGS if ev[f"flag_{f}"][0]]
    assert raised == [flag]
    assert not ev.clean[0]


def test_a_second_cutin_ends_the_first_and_flags_it():
    s = simple_cutin()
    second = s.time >= 5.0 - 1e-9
    s.loc[second, "target"] = "d"
    s.loc[second, "spacing_m"] = 8.0
    ev = extract_events(s, params("f"))
    assert list(ev.cutin_vehicle) == ["c", "d"]
    assert bool(ev.flag_second_cutin[0]) and not ev.flag_second_cutin[1]
    assert ev.observed_duration[0] == pytest.approx(1.9)  # c sensed from 3.0 to 4.9 s


def test_collision_from_the_collision_table_with_its_time():
    s = simple_cutin(gap0=40.0, v_c=28.0)
    collisions = pd.DataFrame({"time": [5.5], "collider": ["f"], "victim": ["c"]})
    ev = extract_events(s, params("f"), collisions)
    assert bool(ev.observed_collision[0]) and ev.collision_time[0] == pytest.approx(2.5)


def test_events_do_not_depend_on_row_order():
    s = pd.concat([simple_cutin(), simple_cutin().assign(vehicle="g", target=lambda d: d.target + "2")])
    a = extract_events(s, params("f", "g"))
    b = extract_events(s.sample(frac=1.0, random_state=3), params("f", "g"))
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"before": 0.0}, "before must be > 0"),
        ({"horizon": float("nan")}, "horizon must be > 0"),
        ({"length": -1.0}, "length must be >= 0"),
    ],
)
def test_bad_windows_are_refused(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        extract_events(simple_cutin(), params("f"), **kwargs)


def test_missing_columns_and_parameters_are_refused():
    with pytest.raises(ParameterError, match="lack the columns"):
        extract_events(simple_cutin().drop(columns="law"), params("f"))
    with pytest.raises(ParameterError, match="no controller parameters"):
        extract_events(simple_cutin(), params("x"))


def test_recording_step_and_no_events():
    assert recording_step(simple_cutin()) == pytest.approx(0.1)
    ev, windows = extract_events(follower_states(np.round(np.arange(0, 3, H), 1)), params("f"), windows=True)
    assert len(ev) == 0 and windows is None


def test_sumo_ssm_columns_take_the_pair_inside_the_window():
    from analysis.traffic.events import sumo_ssm_columns

    ev = pd.DataFrame({"follower": ["f", "g"], "cutin_vehicle": ["c", "d"], "time": [10.0, 20.0]})
    log = pd.DataFrame(
        {
            "ego": ["f", "f", "f", "c", "g"],
            "foe": ["c", "c", "c", "f", "d"],
            "measure": ["minTTC", "minTTC", "maxDRAC", "minTTC", "minTTC"],
            "value": [2.0, 0.5, 1.0, 0.1, np.nan],
            "time": [12.0, 16.0, 11.0, 12.0, 21.0],  # 16 s is past f's window (10 + 5 s)
        }
    )
    out = sumo_ssm_columns(ev, log, horizon=5.0)
    assert out.sumo_ssm_min_ttc.tolist() == [2.0, np.inf]  # the reversed pair and NA are not f's / g's
    assert out.sumo_ssm_max_drac.tolist() == [1.0, 0.0]


def test_neighbours_give_the_cutin_state_and_its_speeds_before_t0():
    """The cut-in vehicle brakes at 2 m/s² from 27 m/s in the adjacent lane before it cuts in at 3 s:
    with the neighbours' records its state at t^l and its speeds over [t^l, t0) are theirs (the replay's
    input), not a constant speed carried back."""
    states = simple_cutin()
    t = np.round(np.arange(0.0, 3.0 - 1e-9, H), 1)
    v_c = 25.0 + 2.0 * (3.0 - t)
    neighbours = pd.DataFrame(
        {"time": t, "vehicle": "f", "other": "c", "side": 1, "spacing_m": 30.0 + t, "speed_mps": v_c}
    )
    ev, win = extract_events(states, params("f"), windows=True, neighbours=neighbours)
    assert ev.cutin_state_source[0] == "neighbours"
    k = np.flatnonzero(np.isclose(t, 2.0))[0]
    assert ev.cutin_spacing[0] == pytest.approx(32.0) and ev.cutin_speed_difference[0] == pytest.approx(
        v_c[k] - 30.0
    )
    np.testing.assert_allclose(win.cutin_own_speed[0], np.concatenate([v_c[k:], [25.0]]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("window", [(1.0, 1.5), (2.0, 2.95), (3.05, 4.0)])
def test_yielding_at_other_steps_than_the_cutin_raises_no_flag(window):
    """Only a cut-in vehicle first sensed while it merges (``yielding`` at ``t0`` = 3 s) is ``yielded``.

    Yielding before the history, to the previous vehicle inside [t^l, t0), or to the cut-in
    vehicle after t0 (it was sensed in the lane first) is not.
    """
    states = simple_cutin()
    ev = extract_events(states.assign(yielding=states.time.between(*window)), params("f"))
    assert len(ev) == 1 and bool(ev.clean[0]) and not ev.flag_yielded[0]
