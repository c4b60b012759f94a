"""How long controlled vehicles stood where nothing ahead held them (from a plug run's states)."""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["longest_free_standstill_s"]


def longest_free_standstill_s(
    states: pd.DataFrame, lane: str, *, step_s: float, clear_ahead_m: float = 15.0, stopped_mps: float = 0.1
) -> float:
    """The longest time (s) one vehicle stood on ``lane`` with no sensed vehicle close ahead.

    A vehicle stands when its speed is below ``stopped_mps``; nothing holds it when it senses no
    vehicle or one more than ``clear_ahead_m`` away (spacing). On an acceleration lane that is a
    vehicle waiting at the lane's end for a gap, not a queue.

    Parameters
    ----------
    states : DataFrame
        ``states.parquet`` of ``cutin-acc plug`` (one row per controlled vehicle and recorded
        step): ``time``, ``vehicle``, ``lane``, ``speed_mps``, ``target``, ``spacing_m``.
    lane : str
        A SUMO lane id.
    step_s : float
        The recording interval (s): consecutive rows of a vehicle are this far apart.

    Returns
    -------
    float
        0 when no vehicle stood there.

    Examples
    --------
    >>> rows = [(t / 10, "a", "e_0", 0.0, "", float("nan")) for t in range(30)]
    >>> rows += [(t / 10, "b", "e_0", 0.0, "a", 8.0) for t in range(50)]  # in a queue behind a
    >>> states = pd.DataFrame(rows, columns=["time", "vehicle", "lane", "speed_mps", "target", "spacing_m"])
    >>> round(longest_free_standstill_s(states, "e_0", step_s=0.1), 6)
    3.0
    """
    on = states[states.lane == lane]
    free = (on.speed_mps < stopped_mps) & (
        on.target.isna() | (on.target == "") | (on.spacing_m > clear_ahead_m)
    )
    longest = 0
    for _, rows in on[free].groupby("vehicle"):
        steps = np.round(rows.time.to_numpy() / step_s).astype(np.int64)
        breaks = np.flatnonzero(np.diff(steps) != 1)
        runs = np.diff(np.concatenate([[-1], breaks, [len(steps) - 1]]))
        longest = max(longest, int(runs.max()))
    return longest * step_s
