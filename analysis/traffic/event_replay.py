"""Replay of traffic cut-ins (prediction a): the exact follower model driven by what was observed.

For every event of :func:`analysis.traffic.events.extract_events` the follower's
delay equation (:func:`analysis.engine.replay.replay`, with the network profile's
demand bounds and set speed) is run from the follower's recorded state at
``t^l`` and its recorded readings before (the delay line's history), with the
sensed vehicles' observed motion as input: the previous vehicle's
accelerations from its sensed speeds until the cut-in, the cut-in vehicle's
from its sensed speeds after it (before it, from its own records when it is
controlled, else zero: the constant speed its state at ``t^l`` was carried
back with). The replayed gap is taken on the recording grid over the same
samples as the observed one (the cut-in vehicle sensed), so
``replay_min_gap - observed_min_gap`` measures how far the two engines part
in traffic.

Positions: SUMO's default update is Euler (``x_k = x_{k-1} + v_k·h``, checked on
recorded pairs of controlled vehicles to 1e-14 m), which places an
accelerating vehicle ``h/2·Δv`` ahead of the exact motion. ``replay_min_gap``
therefore compares like with like: the replayed follower's speeds integrated
as SUMO integrates them, against the cut-in vehicle's observed positions (the
observed gap plus the integrated speed difference). ``replay_min_gap_exact``
is the replay engine's own continuous gap (the follower's exact position
against the cut-in vehicle's exact kinematics): its difference from the
former is the position scheme's O(h) error, not the model's.

The network profile's collision avoidance is modelled when its stopping
spacing is given (``avoidance_spacing``): the replay computes it as the
plugin does (:func:`analysis.engine.replay.replay`). What the replay does not model
is flagged on the event (the jerk limit, SUMO's safe speed in hand-over
zones, a second cut-in...): ``replay_modelled`` is true where the event has no
flag but what the replay models (:data:`MODELLED_FLAGS`, plus
``avoidance`` when it was given); the error is reported on clean events, on
modelled ones and per flag kind.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pandas as pd

from acc_controller.catalogue import CATALOGUE_COLUMNS, ParameterCatalogue
from acc_controller.controller import AccController
from acc_controller.delay_line import delay_in_steps
from acc_controller.validation import ParameterError
from analysis.engine.replay import replay
from analysis.traffic.events import FLAGS, EventWindows

__all__ = ["REPLAY_COLUMNS", "MODELLED_FLAGS", "replay_events"]

#: The controller's avoidance onset (m/s²): a needed deceleration weaker than this leaves the law alone.
AVOIDANCE_ONSET = float(inspect.signature(AccController).parameters["avoidance_onset"].default)
#: Flags the replay always models: the demand bounds, the set-speed law, and a follower that yields
#: to a merging vehicle (the replay is driven by whatever the sensor reported, in its lane or not).
MODELLED_FLAGS = ("bound", "speed_control", "yielded")

#: Columns :func:`replay_events` returns.
REPLAY_COLUMNS = (
    "replayed",
    "replay_min_gap",
    "replay_t_min_gap",
    "replay_collision",
    "replay_min_gap_exact",
    "replay_modelled",
)

_START = ("follower_speed", "follower_accel", "leader_spacing", "leader_speed_difference", "cutin_spacing")


def replay_events(
    events: pd.DataFrame,
    windows: EventWindows | None,
    *,
    delay: float,
    demand_bounds: tuple[float, float] = (-math.inf, math.inf),
    max_braking: float | None = None,
    length: float = 3.0,
    substeps: int = 10,
    avoidance_spacing: float | None = None,
) -> pd.DataFrame:
    """Replay every event that has a complete state at ``t^l``; :data:`REPLAY_COLUMNS` per event.

    Parameters
    ----------
    events, windows
        :func:`analysis.traffic.events.extract_events` with ``windows=True``.
    delay : float
        The run's sensing delay θ (s), a whole number (``>= 1``) of recording steps.
    demand_bounds : (low, high)
        The network profile's ``(min_accel, max_accel)`` (m/s²); unbounded for the study's law.
    max_braking : float, optional
        u_b (m/s²) of a ``max-braking`` response; ``None``: linear.
    length : float
        l' (m): gap = spacing - l', as in the events.
    substeps : int
        Sub-steps per step of :func:`analysis.engine.replay.replay`.
    avoidance_spacing : float, optional
        The network profile's :attr:`~acc_controller.network_profile.NetworkProfile.avoidance_spacing`
        (m): the replay models its collision avoidance (with the controller's onset,
        :data:`AVOIDANCE_ONSET`); ``None``: not modelled (the study's law has none).

    Returns
    -------
    pandas.DataFrame
        ``replayed`` (False where the state at ``t^l`` is incomplete: no leader
        sensed, records missing), the replayed minimum gap over the samples where
        the cut-in vehicle was sensed (m), its time after ``t0`` (s), whether
        the replayed gap closed there, and ``replay_modelled`` (replayed, and no
        flag but those of the laws the replay modelled).

    Raises
    ------
    ParameterError
        A delay that is not a whole number of steps (``>= 1``); table and windows that differ.

    Examples
    --------
    See :func:`analysis.traffic.events.extract_events`'s example: a follower at constant speed
    behind a vehicle at the desired spacing, then a slower cut-in vehicle; the replay
    brakes (the recorded follower did not), so its minimum gap is larger:

    >>> import numpy as np, pandas as pd
    >>> from analysis.traffic.events import extract_events
    >>> from analysis.traffic.event_replay import replay_events
    >>> t = np.round(np.arange(0, 5.01, 0.1), 1)
    >>> cut = t >= 3.0
    >>> states = pd.DataFrame({
    ...     "time": t, "vehicle": "f", "speed_mps": 20.0, "accel_mps2": 0.0, "lane": "e_0",
    ...     "target": np.where(cut, "c", "l"), "spacing_m": np.where(cut, 25.0 - 2.0 * (t - 3.0), 31.24),
    ...     "target_speed_mps": np.where(cut, 18.0, 20.0), "law": "gap", "road_set": ""})
    >>> params = pd.DataFrame({"ks": [0.26], "kv": [0.71], "ka": [-1.31], "time_gap": [1.18],
    ...                        "standstill": [7.64], "lag": [0.37]}, index=["f"])
    >>> ev, win = extract_events(states, params, horizon=2.0, windows=True)
    >>> r = replay_events(ev, win, delay=0.3)
    >>> bool(r.replayed[0]), round(float(ev.observed_min_gap[0]), 3), bool(r.replay_min_gap[0] > 18.0)
    (True, 18.0, True)
    """
    out = pd.DataFrame(index=events.index)
    out["replayed"] = False
    out["replay_min_gap"] = np.nan
    out["replay_t_min_gap"] = np.nan
    out["replay_collision"] = False
    out["replay_min_gap_exact"] = np.nan
    out["replay_modelled"] = False
    if len(events) == 0 or windows is None:
        return out
    h = windows.step
    steps, rest = delay_in_steps(float(delay), h)
    if rest != 0.0 or steps < 1:
        raise ParameterError(
            f"the replay needs a delay of a whole number (>= 1) of recording steps of {h!r} s, got {delay!r} s"
        )
    if windows.present.shape[0] != len(events):
        raise ParameterError(f"windows hold {windows.present.shape[0]} events, the table {len(events)}")
    col0 = windows.start_column
    start = np.column_stack([events[c].to_numpy(dtype=float) for c in _START])
    before = windows.present[:, : col0 + 1].all(axis=1)
    ok = (
        np.isfinite(start).all(axis=1)
        & before
        & np.isfinite(events["cutin_speed_difference"].to_numpy(float))
    )
    rows = np.flatnonzero(ok)
    if rows.size == 0:
        return out
    ev = events.iloc[rows]
    w = {name: getattr(windows, name)[rows] for name in ("spacing", "target_speed", "is_leader", "is_cutin")}
    ts = w["target_speed"]
    dv = np.nan_to_num(np.diff(ts, axis=1) / h, nan=0.0)
    n = ts.shape[1] - 1
    leader_pair = w["is_leader"][:, 1:] & w["is_leader"][:, :-1]
    leader_accel = np.where(leader_pair, dv, 0.0)
    cut_pair = w["is_cutin"][:, 1:] & w["is_cutin"][:, :-1]
    cutin_accel = np.where(cut_pair, dv, 0.0)
    own = windows.cutin_own_speed[rows]
    own_accel = np.nan_to_num(np.diff(own, axis=1) / h, nan=0.0)  # zero when not recorded
    cutin_accel[:, :col0] = own_accel
    v_f = ev["follower_speed"].to_numpy(float)
    history = windows.history[rows]
    # readings that are missing (or of another vehicle) before t^l: the constant-speed history
    ages = h * (np.arange(history.shape[1]) + 1.0)
    s_l = ev["leader_spacing"].to_numpy(float)
    v_l = v_f + ev["leader_speed_difference"].to_numpy(float)
    gaps = np.isnan(history).any(axis=-1)
    fill = np.stack(
        [
            s_l[:, None] - (v_l - v_f)[:, None] * ages,
            np.broadcast_to(v_l[:, None], gaps.shape),
            np.broadcast_to(v_f[:, None], gaps.shape),
            np.zeros(gaps.shape),
        ],
        axis=-1,
    )
    history = np.where(gaps[..., None], fill, history)
    params = ParameterCatalogue(**{c: ev[c].to_numpy(float) for c in CATALOGUE_COLUMNS})
    desired = windows.set_speed[rows, 0]
    desired = np.where(np.isfinite(desired), desired, math.inf)
    result = replay(
        params,
        float(delay),
        h,
        v_f,
        ev["follower_accel"].to_numpy(float),
        s_l,
        np.maximum(v_l, 0.0),
        leader_accel[:, :n],
        ev["cutin_spacing"].to_numpy(float),
        np.maximum(v_f + ev["cutin_speed_difference"].to_numpy(float), 0.0),
        cutin_accel[:, :n],
        np.full(rows.size, col0, dtype=np.int64),
        cutin_length=length,
        history=history,
        demand_bounds=demand_bounds,
        desired_speed=desired,
        max_braking=max_braking,
        gap_from_step=np.full(rows.size, col0, dtype=np.int64),
        substeps=substeps,
        avoidance_spacing=avoidance_spacing,
        avoidance_onset=AVOIDANCE_ONSET,
    )
    # SUMO's positions (Euler: x_k = x_{k-1} + v_k·h) of the replayed follower against the cut-in
    # vehicle where it was observed: the observed gap plus the integrated speed difference.
    recorded_speed = windows.follower_speed[rows]
    lead = h * np.cumsum(np.nan_to_num(recorded_speed[:, 1:] - result.follower[:, 1:, 1]), axis=1)
    euler_gap = w["spacing"] - length + np.concatenate([np.zeros((rows.size, 1)), lead], axis=1)
    gap = np.where(w["is_cutin"], euler_gap, np.inf)
    k = np.argmin(gap, axis=1)
    min_gap = gap[np.arange(rows.size), k]
    exact = np.where(w["is_cutin"], result.gap, np.inf).min(axis=1)
    idx = events.index[rows]
    out.loc[idx, "replayed"] = True
    out.loc[idx, "replay_min_gap"] = min_gap
    out.loc[idx, "replay_t_min_gap"] = (k - col0) * h
    out.loc[idx, "replay_collision"] = min_gap <= 0
    out.loc[idx, "replay_min_gap_exact"] = exact
    modelled = MODELLED_FLAGS + (("avoidance",) if avoidance_spacing is not None else ())
    others = [f"flag_{f}" for f in FLAGS if f not in modelled and f"flag_{f}" in ev]
    out.loc[idx, "replay_modelled"] = ~ev[others].to_numpy(bool).any(axis=1) if others else True
    return out
