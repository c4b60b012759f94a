"""Cut-in events in a plug run's recorded states: detection, the study's initial states, outcomes, flags.

A *cut-in event* (issue 13) is a step at which a controlled vehicle's sensed
vehicle changes to another one that is closer than the previous one while the
follower keeps its lane; the new vehicle is then ahead in the follower's lane
(the sensor is SUMO's ``getLeader``). The follower's own lane change is not a
cut-in; a change across an edge boundary (a new lane id on the next edge) is
not a lane change.

Per event, with ``t0`` the first recorded state at which the new vehicle is
sensed (paper time 0) and the study's ``t^l = t0 - before``:

* the study's initial state at ``t^l`` (docs/design.md §2): follower speed,
  ``Δs_l = s_l - (v_f·τ + l0)``, ``Δv_l``, ``Δs_c``, ``Δv_c`` with the
  follower's own τ and l0. The cut-in vehicle is not sensed before ``t0``, so
  its spacing at ``t^l`` is carried back from ``t0`` with the displacements
  of both vehicles (Euler positions, ``x_k = x_{k-1} + v_k·Δt``): the
  follower's from its recorded speeds; the cut-in vehicle's from its own
  recorded speeds when it is controlled too (``cutin_state_source =
  "recorded"``), else at its speed at ``t0`` held constant, the study's
  assumption before the cut-in (``"constant-speed"``);
* the observed accelerations of the leader (``[t^l, t0)``, while sensed) and
  of the cut-in vehicle (``[t0, t0 + horizon]``, while sensed), from the
  sensed speeds;
* the outcome over ``[t0, t0 + horizon]`` while the cut-in vehicle is sensed:
  minimum gap (spacing minus the study's length l'), instantaneous minimum TTC
  (gap over closing speed, ``inf`` when never closing), the collision from
  SUMO's collision table and its time;
* flags for what breaks the study's assumptions (:data:`FLAGS`); ``clean`` is
  none of them.

Everything here is table work on arrays (no I/O, no SUMO): the window of every
event is gathered at once as ``(n_events, n_window)`` matrices.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd

from acc_controller.validation import ParameterError

__all__ = [
    "SSM_COLUMNS",
    "sumo_ssm_columns",
    "EventWindows",
    "FLAGS",
    "EVENT_COLUMNS",
    "PARAM_COLUMNS",
    "extract_events",
    "recording_step",
]

#: What breaks the study's assumptions, one boolean column ``flag_<name>`` each.
FLAGS = (
    "second_cutin",  # another cut-in in front of the follower inside the window
    "cutin_left",  # the cut-in vehicle stops being sensed (left the lane, out of range)
    "follower_left",  # the follower changed lanes or left the network inside the window
    "leader_changed",  # the sensed vehicle in [t^l - history, t0) was not always the previous one
    "bound",  # a demand bound or jerk limit set the demand (law == "bound")
    "speed_control",  # speed control set the demand (law == "cruise")
    "avoidance",  # collision avoidance set the demand (law == "avoid")
    "road",  # SUMO's safe speed in a hand-over zone set the speed (road_set != "")
    "truncated",  # the window (with its history) is cut by the start or the end of the records
    "other_law",  # a law label this table does not know set the demand (not in KNOWN_LAWS)
    "yielded",  # the follower sensed the cut-in vehicle before its lane change (the merge yielding)
)
#: The ``law`` labels of the plug runs' states (``""``: no record); any other one sets ``other_law``.
KNOWN_LAWS = ("gap", "cruise", "bound", "avoid", "")
#: Controller parameters per follower (the columns of the ``params`` table).
PARAM_COLUMNS = ("ks", "kv", "ka", "time_gap", "standstill", "lag")
#: Columns of :func:`extract_events`' table, in order (then ``flag_*`` and ``clean``).
EVENT_COLUMNS = (
    "event",
    "follower",
    "cutin_vehicle",
    "previous_vehicle",
    "time",
    "time_start",
    "lane",
    "previous_lane",
    *PARAM_COLUMNS,
    "follower_speed",
    "follower_accel",
    "leader_spacing",
    "leader_spacing_deviation",
    "leader_speed_difference",
    "cutin_spacing",
    "cutin_spacing_deviation",
    "cutin_speed_difference",
    "cutin_state_source",
    "accepted_gap",
    "cutin_speed",
    "cutin_relative_speed",
    "leader_accel_min",
    "leader_accel_max",
    "cutin_accel_min",
    "cutin_accel_max",
    "cutin_accel_mean",
    "observed_duration",
    "observed_min_gap",
    "observed_t_min_gap",
    "observed_min_ttc",
    "observed_collision",
    "collision_time",
)


@dataclass(frozen=True)
class EventWindows:
    """The recorded states of every event's window, arrays ``(E, W)`` (``W = (before + horizon)/step + 1``).

    Row ``e`` is event ``e`` of the table; column ``j`` is the state at ``t^l + j·step``
    (column :attr:`start_column` is ``t0``). NaN (or False) where nothing was recorded.

    Attributes
    ----------
    step : float
        Recording step (s).
    start_column : int
        Column of ``t0`` (``before / step``).
    present : bool array
        The follower has a recorded state.
    follower_speed, follower_accel : float arrays
        Its speed (m/s) and realised acceleration (m/s²).
    spacing, target_speed : float arrays
        Spacing (m) to and speed (m/s) of whatever it sensed.
    set_speed : float array
        Its set speed (m/s, ``inf`` for none).
    is_leader, is_cutin : bool arrays
        It sensed the previous vehicle / the cut-in vehicle (contiguously from ``t0``).
    cutin_own_speed : float array, shape (E, start_column + 1)
        The cut-in vehicle's own recorded speed over ``[t^l, t0]`` when it is controlled too.
    history : float array, shape (E, K, 4)
        Readings before ``t^l``, entry ``k`` taken ``k + 1`` steps earlier:
        spacing (m) and speed (m/s) of the vehicle sensed at ``t^l`` (NaN where it
        was another one), own speed (m/s) and acceleration (m/s²).
    """

    step: float
    start_column: int
    present: np.ndarray
    follower_speed: np.ndarray
    follower_accel: np.ndarray
    spacing: np.ndarray
    target_speed: np.ndarray
    set_speed: np.ndarray
    is_leader: np.ndarray
    is_cutin: np.ndarray
    cutin_own_speed: np.ndarray
    history: np.ndarray


#: Columns :func:`sumo_ssm_columns` returns.
SSM_COLUMNS = ("sumo_ssm_min_ttc", "sumo_ssm_max_drac")


def sumo_ssm_columns(events: pd.DataFrame, conflicts: pd.DataFrame, horizon: float = 5.0) -> pd.DataFrame:
    """SUMO's SSM device's minimum TTC and maximum DRAC for each event, over ``[t0, t0 + horizon]``.

    Parameters
    ----------
    events : pandas.DataFrame
        :func:`extract_events`' table (``follower``, ``cutin_vehicle``, ``time``).
    conflicts : pandas.DataFrame
        The device's conflicts (columns ``ego, foe, measure, value, time``; measures
        ``minTTC`` and ``maxDRAC``), e.g. :func:`runner.sumo.events.read_ssm`.
    horizon : float
        The events' window after ``t0`` (s).

    Returns
    -------
    pandas.DataFrame
        ``sumo_ssm_min_ttc`` (s; ``inf`` where the device logged no TTC for the pair in
        the window: it logs only below its threshold, 3 s by default, and ignores the
        cut-in vehicle until it is in the lane) and ``sumo_ssm_max_drac`` (m/s², 0 where
        none was logged), indexed as ``events``.

    Examples
    --------
    >>> import pandas as pd
    >>> from analysis.traffic.events import sumo_ssm_columns
    >>> ev = pd.DataFrame({"follower": ["f"], "cutin_vehicle": ["c"], "time": [10.0]})
    >>> log = pd.DataFrame({"ego": ["f", "f"], "foe": ["c", "c"], "measure": ["minTTC", "maxDRAC"],
    ...                     "value": [1.2, 2.5], "time": [11.0, 10.5]})
    >>> sumo_ssm_columns(ev, log).to_dict("records")
    [{'sumo_ssm_min_ttc': 1.2, 'sumo_ssm_max_drac': 2.5}]
    """
    out = pd.DataFrame(index=events.index)
    out["sumo_ssm_min_ttc"] = np.inf
    out["sumo_ssm_max_drac"] = 0.0
    if len(events) == 0 or len(conflicts) == 0:
        return out
    key = pd.DataFrame(
        {"follower": events["follower"].astype(str).to_numpy(), "cutin_vehicle": events["cutin_vehicle"].astype(str).to_numpy(),
         "t0": events["time"].to_numpy(float), "row": np.arange(len(events))}
    )  # fmt: skip
    log = conflicts.rename(columns={"ego": "follower", "foe": "cutin_vehicle"})
    log = log.assign(follower=log["follower"].astype(str), cutin_vehicle=log["cutin_vehicle"].astype(str))
    merged = key.merge(log, on=["follower", "cutin_vehicle"])
    inside = (merged["time"] >= merged["t0"] - 1e-9) & (merged["time"] <= merged["t0"] + horizon + 1e-9)
    merged = merged[inside & merged["value"].notna()]
    ttc = merged[merged["measure"] == "minTTC"].groupby("row")["value"].min()
    drac = merged[merged["measure"] == "maxDRAC"].groupby("row")["value"].max()
    col_ttc = out.columns.get_loc("sumo_ssm_min_ttc")
    col_drac = out.columns.get_loc("sumo_ssm_max_drac")
    out.iloc[ttc.index.to_numpy(), col_ttc] = ttc.to_numpy()
    out.iloc[drac.index.to_numpy(), col_drac] = drac.to_numpy()
    return out


def recording_step(states: pd.DataFrame) -> float:
    """The interval (s) between a vehicle's recorded states: the smallest step between distinct times.

    Examples
    --------
    >>> import pandas as pd
    >>> from analysis.traffic.events import recording_step
    >>> recording_step(pd.DataFrame({"time": [0.0, 0.1, 0.1, 0.3]}))
    0.1
    """
    times = np.unique(np.asarray(states["time"], dtype=float))
    if times.size < 2:
        raise ParameterError("states must hold at least two recorded times to find the step")
    return float(np.round(np.diff(times).min(), 9))


def _edge_and_index(lanes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge and lane index codes of SUMO lane ids (``edge_index``; internal lanes ``:node_k_i`` alike)."""
    codes, uniques = pd.factorize(lanes)
    split = [str(u).rsplit("_", 1) for u in uniques]
    edge_codes, _ = pd.factorize(np.array([p[0] for p in split] + [""], dtype=object))
    index = np.array([int(p[1]) if len(p) == 2 and p[1].isdigit() else -1 for p in split] + [-1])
    return edge_codes[codes], index[codes]


def extract_events(
    states: pd.DataFrame,
    params: pd.DataFrame,
    collisions: pd.DataFrame | None = None,
    *,
    length: float = 3.0,
    before: float = 1.0,
    horizon: float = 5.0,
    end_time: float | None = None,
    history: float = 1.0,
    windows: bool = False,
    neighbours: pd.DataFrame | None = None,
) -> pd.DataFrame | tuple[pd.DataFrame, EventWindows]:
    """The cut-in events of a plug run's states, one row each (:data:`EVENT_COLUMNS`).

    Parameters
    ----------
    states : pandas.DataFrame
        :attr:`runner.sumo.plug.PlugResult.states` (columns ``time, vehicle, speed_mps,
        accel_mps2, lane, target, spacing_m, target_speed_mps, law, road_set``), at
        one recording step.
    params : pandas.DataFrame
        The controller of every follower, indexed by vehicle id, columns
        :data:`PARAM_COLUMNS` (τ and l0 give the deviations).
    collisions : pandas.DataFrame, optional
        :attr:`runner.sumo.plug.PlugResult.collisions` (``time, collider, victim``).
    length : float
        The study's vehicle length l' (m): gap = spacing - l' (the network
        profile's ``reference_length``, which its spacings include).
    before : float
        ``t0 - t^l`` (s), the study's 1 s.
    horizon : float
        Outcome window after ``t0`` (s), the study's ``time.end`` (5 s).
    end_time : float, optional
        Last state time of the run (s); default the last recorded time. A window
        that reaches past it is flagged ``truncated``.
    history : float
        How far (s) before ``t^l`` the follower's readings must be of the previous
        vehicle (the delay line still acts on them; flag ``leader_changed``) and
        recorded (else ``truncated``); with ``windows`` they are its history.
    windows : bool
        Also return the events' :class:`EventWindows` (what a replay needs; ``None``
        without events).
    neighbours : pandas.DataFrame, optional
        The adjacent-lane leaders of the controlled vehicles per step (columns
        ``time, vehicle, other, spacing_m, speed_mps``, as recorded by
        :class:`runner.sumo.events.NeighbourRecorder`): where it holds the cut-in vehicle
        beside the follower at ``t^l``, its spacing and speed there are taken from
        it (``cutin_state_source = "neighbours"``) instead of being carried back.

    Returns
    -------
    pandas.DataFrame
        One row per event in the order (time, follower); ``time`` is ``t0`` and
        ``time_start`` ``t^l`` (SUMO times, s); ``*_accel_*`` in m/s²; times of
        the outcome (``observed_t_min_gap``, ``collision_time``) relative to
        ``t0``; ``observed_min_ttc`` is ``inf`` when the gap never closes and 0
        once it is closed; quantities that the window does not hold are NaN.

    Raises
    ------
    ParameterError
        Missing columns, a follower without parameters, bad window lengths.

    Examples
    --------
    One follower ``f`` behind ``l``; ``c`` appears 20 m ahead at t = 2.5 s (30 m/s for f, 25 m/s
    for c, all at constant speed):

    >>> import numpy as np, pandas as pd
    >>> from analysis.traffic.events import extract_events
    >>> t = np.round(np.arange(0, 4.01, 0.1), 1)
    >>> cut = t >= 2.5
    >>> states = pd.DataFrame({
    ...     "time": t, "vehicle": "f", "speed_mps": 30.0, "accel_mps2": 0.0, "lane": "e_0",
    ...     "target": np.where(cut, "c", "l"),
    ...     "spacing_m": np.where(cut, 23.0 - 5.0 * (t - 2.5), 50.0),
    ...     "target_speed_mps": np.where(cut, 25.0, 30.0), "law": "gap", "road_set": ""})
    >>> params = pd.DataFrame({"ks": [0.26], "kv": [0.71], "ka": [-1.31], "time_gap": [1.18],
    ...                        "standstill": [7.64], "lag": [0.37]}, index=["f"])
    >>> ev = extract_events(states, params, horizon=1.0)
    >>> ev[["follower", "cutin_vehicle", "time", "time_start", "accepted_gap"]].to_dict("records")
    [{'follower': 'f', 'cutin_vehicle': 'c', 'time': 2.5, 'time_start': 1.5, 'accepted_gap': 20.0}]
    >>> round(float(ev.cutin_spacing[0]), 6), round(float(ev.observed_min_gap[0]), 6)  # 23 + 1 s · 5 m/s
    (28.0, 15.0)
    >>> round(float(ev.observed_min_ttc[0]), 6), bool(ev.clean[0])
    (3.0, True)
    """
    required = ("time", "vehicle", "speed_mps", "accel_mps2", "lane", "target", "spacing_m")
    required += ("target_speed_mps", "law", "road_set")
    missing = [c for c in required if c not in states.columns]
    if missing:
        raise ParameterError(f"states lack the columns {missing} (a plug run's states.parquet has them)")
    if not (math.isfinite(before) and before > 0):
        raise ParameterError(f"before must be > 0 s, got {before!r}")
    if not (math.isfinite(horizon) and horizon > 0):
        raise ParameterError(f"horizon must be > 0 s, got {horizon!r}")
    if not (math.isfinite(length) and length >= 0):
        raise ParameterError(f"length must be >= 0 m, got {length!r}")
    missing = [c for c in PARAM_COLUMNS if c not in params.columns]
    if missing:
        raise ParameterError(f"params lack the columns {missing}")
    if len(states) < 2:
        return (_empty(), None) if windows else _empty()
    dt = recording_step(states)
    # one code space for vehicles and targets ("" = none, code 0), factorized column by column
    v_codes, v_names = pd.factorize(states["vehicle"], sort=False)
    t_codes, t_names = pd.factorize(states["target"].fillna(""), sort=False)
    names = (
        pd.Index([""])
        .append(pd.Index(np.asarray(v_names, dtype=object)))
        .append(pd.Index(np.asarray(t_names, dtype=object)))
        .unique()
    )
    codes = np.concatenate(
        [
            names.get_indexer(np.asarray(v_names, dtype=object))[v_codes],
            names.get_indexer(np.asarray(t_names, dtype=object))[t_codes],
        ]
    )
    names = np.asarray(names, dtype=object)
    none_code = 0  # "" is factorized first
    n_all = np.round(states["time"].to_numpy(dtype=float) / dt).astype(np.int64)
    order = np.lexsort((n_all, codes[: len(states)]))
    vcode, tcode = codes[: len(states)][order], codes[len(states) : 2 * len(states)][order]
    n = n_all[order]
    n_rows = len(states)

    def column(name: str) -> np.ndarray:
        return states[name].to_numpy(dtype=float)[order]

    speed, accel = column("speed_mps"), column("accel_mps2")
    spacing, tspeed = column("spacing_m"), column("target_speed_mps")
    set_speed = column("set_speed_mps") if "set_speed_mps" in states.columns else np.full(n_rows, np.inf)
    lane_codes, lane_names = pd.factorize(states["lane"].fillna(""))
    lane_codes = lane_codes[order]
    lane_names = np.asarray(lane_names, dtype=object)
    edge, index = _edge_and_index(lane_names)
    edge, index = edge[lane_codes], index[lane_codes]
    law_codes, law_names = pd.factorize(states["law"].fillna(""))
    law_names = np.asarray(law_names, dtype=object)
    law = law_names[law_codes[order]] if len(law_names) else np.full(n_rows, "", object)
    road_codes, road_names = pd.factorize(states["road_set"].fillna(""))
    road = (
        (np.asarray(road_names, dtype=object) != "")[road_codes[order]]
        if len(road_names)
        else np.zeros(n_rows, bool)
    )
    yielding = (
        states["yielding"].fillna(False).to_numpy(dtype=bool)[order]
        if "yielding" in states.columns
        else np.zeros(n_rows, bool)
    )
    time_values = states["time"].to_numpy(dtype=float)

    # --- detection: consecutive rows of one vehicle, target changed to a closer vehicle, lane kept
    prev = np.arange(n_rows) - 1
    ok = np.zeros(n_rows, dtype=bool)
    ok[1:] = (vcode[1:] == vcode[:-1]) & (n[1:] == n[:-1] + 1)
    prev = np.maximum(prev, 0)
    has_target = tcode != none_code
    lane_change = (edge == edge[prev]) & (index != index[prev])
    is_event = (
        ok & has_target & has_target[prev] & (tcode != tcode[prev]) & (spacing < spacing[prev]) & ~lane_change
    )
    rows = np.flatnonzero(is_event)
    if rows.size == 0:
        return (_empty(), None) if windows else _empty()

    # --- windows: row of (vehicle, n0 + k) for k = -nb .. nh, -1 where not recorded
    nb, nh = int(round(before / dt)), int(round(horizon / dt))
    if nb < 1:
        raise ParameterError(f"before ({before} s) must be at least one recording step ({dt} s)")
    nk = int(round(history / dt))
    n_min = int(n.min())
    stride = int(n.max()) - n_min + nk + nb + nh + 3
    key = vcode.astype(np.int64) * stride + (n - n_min + nk + nb + 1)  # sorted: rows are by (vehicle, time)
    offsets = np.arange(-nb - nk, nh + 1)
    wanted = key[rows][:, None] + offsets[None, :]
    pos = np.searchsorted(key, wanted).clip(0, len(key) - 1)
    W_all = np.where(key[pos] == wanted, pos, -1)  # (E, nk + nb + nh + 1)
    W_hist, W = W_all[:, :nk], W_all[:, nk:]
    offsets = offsets[nk:]
    present = W >= 0
    Wc = np.where(present, W, 0)
    E = rows.size
    col0 = nb  # t0's column
    c_code = tcode[rows]
    p_code = tcode[rows - 1]
    f_code = vcode[rows]

    def take(a, fill=np.nan):
        out = a[Wc]
        if out.dtype == bool:
            return out & present
        out = out.astype(float) if out.dtype.kind in "iuf" else out
        if out.dtype.kind == "f":
            out[~present] = fill
        return out

    tg = np.where(present, tcode[Wc], -2)
    is_c = tg == c_code[:, None]
    is_p = tg == p_code[:, None]
    # the run continues: c sensed contiguously from t0 until col_end (exclusive)
    after = np.arange(W.shape[1]) >= col0
    not_c_after = after[None, :] & ~is_c
    ends = np.where(not_c_after.any(axis=1), np.argmax(not_c_after, axis=1), W.shape[1])
    in_c = after[None, :] & (np.arange(W.shape[1])[None, :] < ends[:, None])

    # --- flags
    last_time = float(time_values.max()) if end_time is None else float(end_time)
    first_time = float(time_values.min())
    t0 = n[rows] * dt
    truncated = (t0 + horizon > last_time + 1e-9) | (t0 - before < first_time - 1e-9)
    gone = ~present & after[None, :]
    # what ended the cut-in vehicle's window
    end_row = np.take_along_axis(Wc, np.minimum(ends, W.shape[1] - 1)[:, None], axis=1)[:, 0]
    end_present = (ends < W.shape[1]) & np.take_along_axis(
        present, np.minimum(ends, W.shape[1] - 1)[:, None], axis=1
    )[:, 0]
    end_prev = np.take_along_axis(Wc, np.maximum(ends - 1, 0)[:, None], axis=1)[:, 0]
    follower_lane_change = (
        end_present & (edge[end_row] == edge[end_prev]) & (index[end_row] != index[end_prev])
    )
    second = (
        end_present & ~follower_lane_change & has_target[end_row] & (spacing[end_row] < spacing[end_prev])
    )
    cutin_left = end_present & ~follower_lane_change & ~second
    # a follower lane change anywhere in the window after t0, or the follower gone before the horizon
    win_edge = np.where(present, edge[Wc], -1)
    win_index = np.where(present, index[Wc], -1)
    lc = (win_edge[:, 1:] == win_edge[:, :-1]) & (win_index[:, 1:] != win_index[:, :-1])
    lc &= present[:, 1:] & present[:, :-1] & after[None, 1:]
    follower_left = lc.any(axis=1) | (gone.any(axis=1) & ~truncated)
    before_cols = ~after[None, :] & present
    # ... also in the history before t^l, which the delay line still acts on
    hist_rec = W_hist >= 0
    hist_other = hist_rec & (tcode[np.where(hist_rec, W_hist, 0)] != p_code[:, None])
    leader_changed = (before_cols & ~is_p).any(axis=1) | ~present[:, 0] | hist_other.any(axis=1)
    truncated |= ~hist_rec.all(axis=1)
    # the controller's law and the road over [t^l, end of the cut-in vehicle's window)
    relevant = present & (np.arange(W.shape[1])[None, :] < ends[:, None])
    win_law = np.where(relevant, law[Wc], "")
    flags = {
        "second_cutin": second,
        "cutin_left": cutin_left,
        "follower_left": follower_left,
        "leader_changed": leader_changed,
        "bound": (win_law == "bound").any(axis=1),
        "speed_control": (win_law == "cruise").any(axis=1),
        "avoidance": (win_law == "avoid").any(axis=1),
        "road": (road[Wc] & relevant).any(axis=1),
        "truncated": truncated,
        "other_law": (~np.isin(win_law, KNOWN_LAWS)).any(axis=1),
        "yielded": yielding[rows],
    }

    # --- follower parameters
    followers = names[f_code].astype(str)
    unknown = sorted(set(followers) - set(params.index.astype(str)))
    if unknown:
        raise ParameterError(f"no controller parameters for the followers {unknown[:3]}")
    par = params.copy()
    par.index = par.index.astype(str)
    par = par.loc[followers, list(PARAM_COLUMNS)].reset_index(drop=True)
    tau, l0 = par["time_gap"].to_numpy(float), par["standstill"].to_numpy(float)

    followers_pre = names[f_code].astype(str)
    # --- initial states at t^l (column 0)
    v_f = np.where(present[:, 0], speed[Wc[:, 0]], np.nan)
    a_f = np.where(present[:, 0], accel[Wc[:, 0]], np.nan)
    sensed0 = present[:, 0] & has_target[Wc[:, 0]]
    s_l = np.where(sensed0, spacing[Wc[:, 0]], np.nan)
    v_l = np.where(sensed0, tspeed[Wc[:, 0]], np.nan)
    sp = take(speed)
    disp_f = dt * sp[:, 1 : col0 + 1].sum(axis=1)  # NaN when a step is missing
    s_c0 = spacing[rows]
    v_c0 = tspeed[rows]
    # the cut-in vehicle's own records, when it is controlled
    ckey_base = c_code.astype(np.int64) * stride + (n[rows] - n_min + nk + nb + 1)
    cwanted = ckey_base[:, None] + offsets[None, : col0 + 1]
    cpos = np.searchsorted(key, cwanted).clip(0, len(key) - 1)
    cfound = key[cpos] == cwanted
    recorded = cfound.all(axis=1)
    v_c_rec = np.where(cfound, speed[cpos], np.nan)
    disp_c = np.where(recorded, dt * v_c_rec[:, 1:].sum(axis=1), dt * col0 * v_c0)
    v_c_l = np.where(recorded, v_c_rec[:, 0], v_c0)
    s_c = s_c0 - disp_c + disp_f
    source = np.where(recorded, "recorded", "constant-speed").astype(object)
    v_c_nb = np.full((E, col0 + 1), np.nan)
    if neighbours is not None and len(neighbours):
        nb_t = np.round(neighbours["time"].to_numpy(dtype=float) / dt).astype(np.int64)
        lookup = {
            (int(k), str(f), str(o)): (s_, v_)
            for k, f, o, s_, v_ in zip(
                nb_t,
                neighbours["vehicle"],
                neighbours["other"],
                neighbours["spacing_m"],
                neighbours["speed_mps"],
            )
        }
        c_names = names[c_code].astype(str)
        for e in range(E):
            hit = lookup.get((int(n[rows[e]] - nb), followers_pre[e], c_names[e]))
            if hit is not None:
                s_c[e], v_c_l[e] = hit
                source[e] = "neighbours"
                if not recorded[e]:  # its speeds over [t^l, t0) from the neighbours too (the replay's input)
                    seen = [
                        lookup.get((int(n[rows[e]] - nb + j), followers_pre[e], c_names[e]))
                        for j in range(col0)
                    ]
                    if all(x is not None for x in seen):
                        v_c_nb[e] = [x[1] for x in seen] + [v_c0[e]]
    desired = v_f * tau + l0

    # --- observed accelerations (m/s²) from the sensed speeds
    ts = take(tspeed)
    dv = np.diff(ts, axis=1) / dt
    pair_p = is_p[:, 1:] & is_p[:, :-1] & ~after[None, 1:]
    pair_c = in_c[:, 1:] & in_c[:, :-1]

    def masked(stat, values, mask):
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: NaN, as wanted
            out = stat(np.where(mask, values, np.nan), axis=1)
        return np.where(mask.any(axis=1), out, np.nan)

    # --- outcome while the cut-in vehicle is sensed
    gap = take(spacing) - length
    gap_c = np.where(in_c, gap, np.inf)
    k_min = np.argmin(gap_c, axis=1)
    min_gap = gap_c[np.arange(E), k_min]
    closing = sp - ts
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(gap <= 0, 0.0, np.where(closing > 0, gap / closing, np.inf))
    ttc = np.where(in_c, ttc, np.inf)
    collision_time = np.full(E, np.nan)
    if collisions is not None and len(collisions):
        cf = collisions["collider"].astype(str).to_numpy()
        cv = collisions["victim"].astype(str).to_numpy()
        ct = collisions["time"].to_numpy(dtype=float)
        index_of = {}
        for a, b, t in zip(cf, cv, ct):
            index_of.setdefault((a, b), []).append(t)
            index_of.setdefault((b, a), []).append(t)
        c_names = names[c_code].astype(str)
        for e in range(E):
            for t in index_of.get((followers[e], c_names[e]), ()):
                if t0[e] - 1e-9 <= t <= t0[e] + horizon + 1e-9:
                    collision_time[e] = t - t0[e]
                    break

    table = {
        "event": np.arange(E),
        "follower": followers,
        "cutin_vehicle": names[c_code].astype(str),
        "previous_vehicle": names[p_code].astype(str),
        "time": np.round(t0, 9),
        "time_start": np.round(t0 - nb * dt, 9),
        "lane": lane_names[lane_codes[rows]],
        "previous_lane": np.where(present[:, 0], lane_names[lane_codes[Wc[:, 0]]], ""),
        **{c: par[c].to_numpy(float) for c in PARAM_COLUMNS},
        "follower_speed": v_f,
        "follower_accel": a_f,
        "leader_spacing": s_l,
        "leader_spacing_deviation": s_l - desired,
        "leader_speed_difference": v_l - v_f,
        "cutin_spacing": s_c,
        "cutin_spacing_deviation": s_c - desired,
        "cutin_speed_difference": v_c_l - v_f,
        "cutin_state_source": source,
        "accepted_gap": s_c0 - length,
        "cutin_speed": v_c0,
        "cutin_relative_speed": v_c0 - speed[rows],
        "leader_accel_min": masked(np.nanmin, dv, pair_p),
        "leader_accel_max": masked(np.nanmax, dv, pair_p),
        "cutin_accel_min": masked(np.nanmin, dv, pair_c),
        "cutin_accel_max": masked(np.nanmax, dv, pair_c),
        "cutin_accel_mean": masked(np.nanmean, dv, pair_c),
        "observed_duration": (ends - col0 - 1) * dt,
        "observed_min_gap": min_gap,
        "observed_t_min_gap": (k_min - col0) * dt,
        "observed_min_ttc": ttc.min(axis=1),
        "observed_collision": ~np.isnan(collision_time) | (min_gap <= 0),
        "collision_time": collision_time,
    }
    out = pd.DataFrame(table)
    for name in FLAGS:
        out[f"flag_{name}"] = flags[name]
    out["clean"] = ~np.column_stack([flags[f] for f in FLAGS]).any(axis=1)
    order = np.lexsort((out["follower"].to_numpy(dtype=str), out["time"].to_numpy()))
    out = out.iloc[order].reset_index(drop=True)
    out["event"] = np.arange(len(out))
    if not windows:
        return out
    hist_present = W_hist >= 0
    Whc = np.where(hist_present, W_hist, 0)
    hist_same = hist_present & (tcode[Whc] == tg[:, :1])
    own_c = np.zeros((E, col0 + 1))
    own_c[:] = np.nan
    own_c[recorded] = v_c_rec[recorded]
    from_nb = ~recorded & np.isfinite(v_c_nb).all(axis=1)
    own_c[from_nb] = v_c_nb[from_nb]
    win = EventWindows(
        step=dt,
        start_column=col0,
        present=present[order],
        follower_speed=sp[order],
        follower_accel=take(accel)[order],
        spacing=take(spacing)[order],
        target_speed=ts[order],
        set_speed=take(set_speed)[order],
        is_leader=is_p[order],
        is_cutin=in_c[order],
        cutin_own_speed=own_c[order],
        history=np.stack(
            [
                np.where(hist_same, spacing[Whc], np.nan),
                np.where(hist_same, tspeed[Whc], np.nan),
                np.where(hist_present, speed[Whc], np.nan),
                np.where(hist_present, accel[Whc], np.nan),
            ],
            axis=-1,
        )[order, ::-1],
    )
    return out, win


def _empty() -> pd.DataFrame:
    columns = list(EVENT_COLUMNS) + [f"flag_{f}" for f in FLAGS] + ["clean"]
    return pd.DataFrame(
        {c: pd.Series(dtype=bool if c.startswith("flag_") or c == "clean" else float) for c in columns}
    )
