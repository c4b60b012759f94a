"""Scripted motion of the original leader and the cut-in vehicle in SUMO.

Both vehicles follow piecewise-constant accelerations (``[[t_from, a], ...]``,
0 before the first entry; docs/design.md §4.1). Their speeds on the step grid are
computed exactly in advance (:func:`scripted_speeds`, never reversing: a
vehicle that reaches 0 stays stopped until its acceleration is positive
again) and commanded with ``setSpeed`` one step ahead, with every speed check
off (speed mode 32) and lane-change mode 0 (SUMO changes no lane by itself).
With the ballistic position update SUMO's positions are then exact whenever
acceleration switches and stops fall on steps.

The lane change of the cut-in vehicle is one ``changeLane`` command:
instant (SUMO's default model moves it in one step, so it is sent after the
state one step before t = 0 and the vehicle is in the follower's lane at
t = 0), or gradual over ``lane_change`` seconds (``--lanechange.duration``;
sent at ``-duration/2`` so that the vehicle's centre crosses the lane
boundary at t = 0).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from runner.sumo.session import fast_call
from sumo_scenarios.scenario import Scenario
from sumo_scenarios.sumo_inputs import FOLLOWER_LANE, ScenarioLayout

__all__ = ["scripted_speeds", "ScriptedManoeuvres", "SCRIPTED_SPEED_MODE"]

#: Speed mode of the scripted vehicles: all checks off (see runner.sumo.plugin).
SCRIPTED_SPEED_MODE = 32


def scripted_speeds(v0: float, accel: tuple[tuple[float, float], ...], times: np.ndarray) -> np.ndarray:
    """Exact speeds on a time grid under a piecewise-constant acceleration.

    Parameters
    ----------
    v0 : float
        Speed (m/s) at ``times[0]``, ``>= 0``.
    accel : tuple of (t_from, a)
        Acceleration ``a`` (m/s²) from ``t_from`` to the next entry; 0 before
        the first. Entries before ``times[0]`` apply from ``times[0]``.
    times : ndarray, shape (n,)
        Increasing times (s).

    Returns
    -------
    ndarray, shape (n,)
        Speeds (m/s); a speed reaching 0 stays 0 while ``a <= 0``.

    Examples
    --------
    >>> import numpy as np
    >>> scripted_speeds(2.0, ((0.0, -1.0), (3.0, 1.0)), np.arange(6.0)).tolist()
    [2.0, 1.0, 0.0, 0.0, 1.0, 2.0]
    """
    times = np.asarray(times, dtype=float)
    t0, t_end = times[0], times[-1]
    breaks = [t0] + [t for t, _ in accel if t0 < t < t_end] + [np.inf]
    speeds = np.empty_like(times)
    v = float(v0)
    for lo, hi in zip(breaks[:-1], breaks[1:]):
        a = 0.0
        for t_from, value in accel:
            if t_from <= lo + 1e-12:
                a = value
        inside = (times >= lo) & (times < hi)
        v_seg = v + a * (times[inside] - lo)
        speeds[inside] = np.maximum(v_seg, 0.0)
        if np.isfinite(hi):
            v = max(v + a * (hi - lo), 0.0)
    return speeds


class ScriptedManoeuvres:
    """Commands the leader's and the cut-in vehicle's speeds and the lane change, step by step.

    Parameters
    ----------
    conn : libsumo or traci connection
    scenario : Scenario
    layout : ScenarioLayout
    leader_id, cutin_id : str
        SUMO ids of the two vehicles.
    """

    def __init__(
        self,
        conn: Any,
        scenario: Scenario,
        layout: ScenarioLayout,
        leader_id: str = "leader",
        cutin_id: str = "cutin",
    ) -> None:
        self.conn = conn
        self.layout = layout
        self.ids = (leader_id, cutin_id)
        times = layout.times
        self.speeds = {
            leader_id: scripted_speeds(layout.speeds["leader"], scenario.leader.accel, times),
            cutin_id: scripted_speeds(layout.speeds["cutin"], scenario.cutin.accel, times),
        }
        self._commands = list(zip(self.speeds[leader_id].tolist(), self.speeds[cutin_id].tolist()))
        self._command_index = int(round((layout.lane_change_command_time - layout.start) / layout.step))
        self._hold = float(times[-1] - times[0]) + 10.0
        # Under libsumo the SWIG function itself (runner.sumo.session.fast_call).
        self._set_speed = fast_call(conn, "vehicle", "setSpeed")
        for v in self.ids:
            conn.vehicle.setSpeedMode(v, SCRIPTED_SPEED_MODE)
            conn.vehicle.setLaneChangeMode(v, 0)

    @property
    def lane_change_index(self) -> int:
        """Index of the state after which ``changeLane`` is sent."""
        return self._command_index

    def command(self, k: int) -> None:
        """After reading state ``k``: command the speeds of state ``k + 1`` (and the lane change)."""
        set_speed = self._set_speed
        leader_speed, cutin_speed = self._commands[k + 1]
        set_speed(self.ids[0], leader_speed)
        set_speed(self.ids[1], cutin_speed)
        if k == self._command_index:
            self.conn.vehicle.changeLane(self.ids[1], FOLLOWER_LANE, self._hold)
