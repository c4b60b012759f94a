"""The vectorized replay against solve_ivp with events and against the exact engine."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.validation import ParameterError
from analysis.engine.exact import evaluate
from analysis.engine.replay import replay
from analysis.engine.tracks import build_track
from sumo_scenarios.files import load_catalogue, load_scenario
from tests.analysis.bounded_reference import solve_bounded_reference

H, N, THETA, LENGTH = 0.1, 60, 0.3, 3.0
ISO = (-3.5, 2.0)


def _events(seed: int, n_events: int = 6) -> dict:
    """Seeded random events: catalogue sets, states, per-step accelerations, switch steps, and a
    history of constant follower acceleration a0 (its position is quadratic, so the replay's
    cubic interpolation of the sampled history is exact and the reference can use the closed form)."""
    rng = np.random.default_rng(seed)
    sets = load_catalogue().subset(rng.choice(334, n_events, replace=False))
    v0, a0 = rng.uniform(15, 25, n_events), rng.uniform(-1, 1, n_events)
    s_eq = v0 * sets.time_gap + sets.standstill
    ev = {
        "sets": sets,
        "v0": v0,
        "a0": a0,
        "sA": s_eq + rng.uniform(-2, 8, n_events),
        "vA": v0 + rng.uniform(-2, 4, n_events),
        "sB": s_eq + rng.uniform(-8, 0, n_events),
        "vB": v0 + rng.uniform(-5, 0, n_events),
        "accA": np.repeat(rng.uniform(-1, 1, (n_events, 6)), 10, axis=1),
        "accB": np.repeat(rng.uniform(-3, 2, (n_events, 6)), 10, axis=1),
        "switch": rng.integers(5, 15, n_events),
    }
    ages = H * (1 + np.arange(6))[None, :]
    v0c, a0c = v0[:, None], a0[:, None]
    ev["history"] = np.stack(
        [
            ev["sA"][:, None] - ev["vA"][:, None] * ages - (-v0c * ages + 0.5 * a0c * ages**2),
            np.repeat(ev["vA"][:, None], 6, axis=1),
            v0c - a0c * ages,
            np.repeat(a0c, 6, axis=1),
        ],
        axis=-1,
    )
    return ev


def _replay(ev, **kw):
    return replay(
        ev["sets"], THETA, H, ev["v0"], ev["a0"], ev["sA"], ev["vA"], ev["accA"], ev["sB"], ev["vB"], ev["accB"],
        ev["switch"], cutin_length=LENGTH, history=ev["history"], **kw,
    )  # fmt: skip


def _reference(ev, e, *, mode="linear", max_braking=-5.0, **law):
    """solve_ivp with events for event e: follower trajectory function and the cut-in track."""
    leader = build_track(float(ev["sA"][e]), float(ev["vA"][e]), tuple((k * H, float(a)) for k, a in enumerate(ev["accA"][e])), 0.0, N * H)  # fmt: skip
    cutin = build_track(float(ev["sB"][e]), float(ev["vB"][e]), tuple((k * H, float(a)) for k, a in enumerate(ev["accB"][e])), 0.0, N * H)  # fmt: skip
    v0, a0 = float(ev["v0"][e]), float(ev["a0"][e])

    def history(t):
        return np.array([v0 * t + 0.5 * a0 * t * t, v0 + a0 * t, a0])

    ref = solve_bounded_reference(
        ev["sets"].params(e), v0, leader, cutin, t_start=0.0, t_end=N * H, delay=THETA,
        switch_time=ev["switch"][e] * H + THETA, mode=mode, max_braking=max_braking, follower_history=history,
        **law,
    )  # fmt: skip
    return ref, cutin


@pytest.mark.parametrize(
    ("seed", "law", "max_braking"),
    [
        (1, {"demand_bounds": ISO}, None),
        (2, {"demand_bounds": ISO, "desired_speed": 22.0}, None),
        (3, {}, None),
        (4, {"demand_bounds": ISO}, -5.0),
    ],
)
def test_replay_matches_solve_ivp_with_events(seed, law, max_braking):
    """Reference: tests/analysis/bounded_reference.py (solve_ivp, DOP853 at 1e-12, terminal events).

    Tolerances: trajectories and min gap 2e-5 m. The scheme is fourth order on smooth
    stretches and second order on the few sub-steps where the active law changes (measured
    at substeps=10, scripts/replay_accuracy.py: ≤ 2.9e-6 m on trajectories and minimum gaps).
    """
    ev = _events(seed)
    out = _replay(ev, max_braking=max_braking, **law)
    mode = "linear" if max_braking is None else "max-braking"
    for e in range(len(ev["v0"])):
        ref, cutin = _reference(
            ev, e, mode=mode, max_braking=-5.0 if max_braking is None else max_braking, **law
        )
        follower = np.array([ref(t) for t in out.times])
        assert np.abs(follower[:, 0] - out.follower[e, :, 0]).max() <= 2e-5
        ts = np.linspace(ev["switch"][e] * H, N * H, 3001)
        gaps = np.array([cutin.state(np.array([t]))[0][0] - ref(t)[0] - LENGTH for t in ts])
        # the 2 ms grid misses the minimum by <= (1e-3 s)²·|gap''|/2 ≈ 5e-6 m
        assert out.min_gap[e] == pytest.approx(gaps.min(), abs=2e-5)
        assert bool(out.collision[e]) == bool(gaps.min() <= 0)


def test_replay_converges_with_substeps():
    """Halving δ shrinks the error (reference: the same replay at substeps=40)."""
    ev = _events(1)
    fine = _replay(ev, demand_bounds=ISO, substeps=40).min_gap
    errors = [np.abs(_replay(ev, demand_bounds=ISO, substeps=q).min_gap - fine).max() for q in (2, 5, 10)]
    assert errors[0] > errors[1] > errors[2]


@pytest.mark.parametrize("mode", ["linear", "max-braking"])
def test_replay_of_a_study_cut_in_is_the_exact_engine(mode):
    """Reference: analysis.engine.exact.evaluate on the aggressive case (φ = 0.3 s), the replay's window from
    the scenario's start with its constant-speed history: the sensor switches at -φ (step 7), the
    gap counts from the cut-in (step 10). Tolerance 1e-4 m (measured ≤ 1e-5 m)."""
    s = load_scenario("aggressive", {"sensing.anticipation": 0.3, "response.mode": mode})
    exact = evaluate(s)
    n = round((s.time.end - s.time.start) / H)
    times = s.time.start + H * np.arange(n)

    def accel(profile):
        a = np.zeros(n)
        for t_from, value in profile:
            a[times >= t_from - 1e-9] = value
        return a[None, :]

    sets = ParameterCatalogue.from_params(s.controller)
    out = replay(
        sets, s.sensing.delay, H, [s.follower_speed], [0.0], [s.initial_spacing("leader")],
        [s.follower_speed + s.leader.speed_difference], accel(s.leader.accel), [s.initial_spacing("cutin")],
        [s.follower_speed + s.cutin.speed_difference], accel(s.cutin.accel), np.array([7]),
        cutin_length=s.vehicle.length, gap_from_step=np.array([10]),
        max_braking=s.response.max_braking if mode == "max-braking" else None,
    )  # fmt: skip
    assert out.min_gap[0] == pytest.approx(exact.min_gap, abs=1e-4)
    assert out.t_min_gap[0] + s.time.start == pytest.approx(exact.t_min_gap, abs=1e-2)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"delay": 0.25}, r"delay must be a whole number \(>= 1\) of steps"),
        ({"delay": 0.0}, r"delay must be a whole number \(>= 1\) of steps"),
        ({"switch_step": np.array([61])}, r"switch_step must lie in \[0, 60\]"),
        ({"demand_bounds": (1.0, 2.0)}, r"low < 0 < high"),
        ({"substeps": 1}, r"substeps must be an integer >= 2"),
        ({"history": np.zeros((1, 2, 4))}, r"history must have shape \(E, K >= 5, 4\)"),
        ({"leader_accel": np.zeros((1, 5))}, r"leader_accel and cutin_accel must have shape"),
        ({"follower_speed": [-1.0]}, r"follower_speed must be >= 0"),
    ],
)
def test_bad_input_is_refused(change, match):
    sets = ParameterCatalogue.from_params(load_catalogue().params(0))
    args = {
        "params": sets, "delay": THETA, "step": H, "follower_speed": [20.0], "follower_accel": [0.0],
        "leader_spacing": [40.0], "leader_speed": [20.0], "leader_accel": np.zeros((1, N)),
        "cutin_spacing": [20.0], "cutin_speed": [18.0], "cutin_accel": np.zeros((1, N)),
        "switch_step": np.array([5]),
    }  # fmt: skip
    kwargs = {"cutin_length": LENGTH}
    for key, value in change.items():
        (args if key in args else kwargs)[key] = value
    with pytest.raises(ParameterError, match=match):
        replay(**args, **kwargs)


def test_no_cutin_switch_leaves_the_original_target_in_control():
    """switch_step = n: the controller never acts on the cut-in vehicle; a far, equal-speed leader
    at the desired spacing leaves the follower in equilibrium (a_f stays 0 to round-off)."""
    p = load_catalogue().params(0)
    sets = ParameterCatalogue.from_params(p)
    s_eq = 20.0 * p.time_gap + p.standstill
    out = replay(
        sets, THETA, H, [20.0], [0.0], [s_eq], [20.0], np.zeros((1, N)), [s_eq + 50.0], [20.0],
        np.zeros((1, N)), np.array([N]), cutin_length=LENGTH, gap_from_step=np.array([0]),
    )  # fmt: skip
    assert np.abs(out.follower[0, :, 2]).max() < 1e-9
    assert out.min_gap[0] == pytest.approx(s_eq + 50.0 - LENGTH, abs=1e-9)
    assert not out.collision[0] and math.isnan(out.ttc[0])


def _plugin_closed_loop(n_steps: int, h: float, avoidance: bool):
    """The plugin's controller (:class:`AccController`, network-profile bounds) behind a braking vehicle.

    Euler positions as SUMO's (``x_k = x_{k-1} + v_k·h``); the target drives at 14 m/s, 45 m
    ahead of a follower at 22 m/s, and brakes at -3 m/s² from 1 s to 3.5 s.
    """
    from acc_controller.controller import AccController, SensorReadings
    from acc_controller.parameters import EXAMPLE_CONTROLLER, SensingParams

    ctl = AccController(
        h, SensingParams(delay=0.3), demand_bounds=(-3.5, 2.0), avoidance_spacing=5.0 if avoidance else None
    )
    ctl.add(np.array([22.0]), EXAMPLE_CONTROLLER)
    accel = np.where(
        (np.arange(n_steps) * h >= 1.0 - 1e-9) & (np.arange(n_steps) * h < 3.5 - 1e-9), -3.0, 0.0
    )
    x_t, v_t, x_f, v_f = 45.0, 14.0, 0.0, 22.0
    speeds, spacings, avoided = [v_f], [x_t - x_f], False
    for k in range(n_steps):
        readings = SensorReadings(
            np.array([x_t - x_f]),
            np.array([v_t]),
            np.array([0], dtype=np.int64),
            np.array([0], dtype=np.int64),
        )
        v_f = float(ctl.step(readings)[0])
        avoided |= bool(ctl.avoiding[0])
        v_t = max(v_t + accel[k] * h, 0.0)
        x_t, x_f = x_t + v_t * h, x_f + v_f * h
        speeds.append(v_f)
        spacings.append(x_t - x_f)
    return np.array(speeds), np.array(spacings), accel, avoided


@pytest.mark.parametrize("avoidance", [True, False])
def test_replay_with_collision_avoidance_reproduces_the_plugins_controller(avoidance):
    """Reference: the plugin's own controller (discrete, midpoint hold, its avoidance term) stepped
    in a closed loop with SUMO's Euler positions. The replay, given the same law, gives its follower
    speeds to 0.05 m/s and its minimum gap (Euler positions, as event_replay compares) to 0.1 m (what
    is left: the gap law's continuous spacing against the controller's Euler one, O(h)); without the
    avoidance term it misses by metres."""
    from acc_controller.parameters import EXAMPLE_CONTROLLER

    h, n = 0.1, 60
    speeds, spacings, accel, avoided = _plugin_closed_loop(n, h, avoidance)
    assert avoided == avoidance
    sets = ParameterCatalogue.from_params(EXAMPLE_CONTROLLER)
    history = np.tile([45.0, 14.0, 22.0, 0.0], (1, 12, 1))  # the controller's primed (constant) readings
    common = dict(cutin_length=3.0, history=history, demand_bounds=(-3.5, 2.0))
    kinematic_accel = np.diff(np.concatenate([[14.0], np.maximum(14.0 + np.cumsum(accel * h), 0.0)])) / h
    args = (sets, 0.3, h, [22.0], 0.0, 45.0, 14.0, kinematic_accel[None], 45.0, 14.0, kinematic_accel[None])
    modelled = replay(*args, np.array([0]), **common, avoidance_spacing=5.0 if avoidance else None)
    np.testing.assert_allclose(modelled.follower[0, :, 1], speeds, rtol=0, atol=0.05)
    euler_gap = (
        spacings - 3.0 + h * np.cumsum(np.concatenate([[0.0], speeds[1:] - modelled.follower[0, 1:, 1]]))
    )
    assert abs(euler_gap.min() - (spacings - 3.0).min()) < 0.1
    if avoidance:
        unmodelled = replay(*args, np.array([0]), **common)
        assert abs(unmodelled.min_gap[0] - (spacings - 3.0).min()) > 1.0
