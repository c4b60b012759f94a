"""Closed-form motion of the scripted vehicles (original leader, cut-in vehicle).

A scripted vehicle drives at constant speed before the run's start (the
history convention of docs/design.md §2.3), then follows a piecewise-constant
acceleration profile. It never reverses: when its speed reaches 0 under a
negative acceleration it stays stopped until the profile's acceleration is
positive again. Its motion is piecewise quadratic; each piece is stored with
its start time, position, speed and acceleration.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

__all__ = ["Track", "TrackBank", "build_track", "scenario_tracks", "timing_of"]


@dataclass(frozen=True)
class Track:
    """Piecewise-quadratic motion of one vehicle.

    Attributes
    ----------
    starts : numpy.ndarray
        Piece start times (s), shape ``(n,)``, increasing; ``starts[0] = -inf``
        (the constant-speed history).
    positions, speeds, accels : numpy.ndarray
        Position (m), speed (m/s) and acceleration (m/s²) at each piece's
        start, shape ``(n,)``; for the first piece, at the run's start.
    """

    starts: np.ndarray
    positions: np.ndarray
    speeds: np.ndarray
    accels: np.ndarray
    t_ref: float

    @property
    def breakpoints(self) -> np.ndarray:
        """Times (s) at which the acceleration may jump (all finite piece starts)."""
        return self.starts[1:]

    def piece(self, t: np.ndarray, side: int = 1, snap: float = 0.0) -> np.ndarray:
        """Index of the piece holding ``t``.

        At a breakpoint ``side=+1`` takes the later piece, ``side=-1`` the
        earlier; a time within ``snap`` (s) of a breakpoint counts as on it.
        """
        t = np.asarray(t, dtype=float)
        if side > 0:
            return np.searchsorted(self.starts, t + snap, side="right") - 1
        return np.maximum(np.searchsorted(self.starts, t - snap, side="left") - 1, 0)

    def state(
        self, t: np.ndarray, side: int = 1, snap: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), speed (m/s) and acceleration (m/s²) at times ``t`` (see :meth:`piece`)."""
        t = np.asarray(t, dtype=float)
        i = self.piece(t, side, snap)
        return self._on_piece(i, t - np.where(i == 0, self.t_ref, self.starts[i]))

    def state_at(self, t: float, snap: float = 0.0) -> tuple[float, float, float]:
        """:meth:`state` at one time ``t`` (s), the later piece at a breakpoint: the scalar fast path."""
        i = bisect_right(self.starts, t + snap) - 1
        return self._on_piece(i, t - (self.t_ref if i == 0 else self.starts[i]))

    def _on_piece(self, i, dt) -> tuple:
        """Position, speed and acceleration ``dt`` (s) after the reference of piece(s) ``i``."""
        a = self.accels[i]
        return (
            self.positions[i] + self.speeds[i] * dt + 0.5 * a * dt**2,
            self.speeds[i] + a * dt,
            a,
        )


def build_track(
    position: float,
    speed: float,
    profile: tuple[tuple[float, float], ...],
    t_start: float,
    t_end: float,
) -> Track:
    """The track of a vehicle at ``position`` (m) and ``speed`` (m/s) at ``t_start``.

    Parameters
    ----------
    position, speed : float
        State at ``t_start``; ``speed >= 0``.
    profile : tuple of (t_from, a)
        Piecewise-constant acceleration (see :func:`sumo_scenarios.scenario.accel_profile`).
    t_start, t_end : float
        The run's horizon (s); pieces after ``t_end`` are not built.
    """
    # Acceleration schedule on [t_start, t_end): switch times and values.
    times = [t_start]
    values = [0.0]
    for t_from, a in profile:
        if t_from <= t_start:
            values[0] = a
        elif t_from < t_end:
            times.append(t_from)
            values.append(a)
    starts = [-np.inf]
    positions = [position]
    speeds = [speed]
    accels = [0.0]
    t, p, v = t_start, position, speed
    for k, (t_k, a_k) in enumerate(zip(times, values)):
        t_next = times[k + 1] if k + 1 < len(times) else t_end
        # advance (p, v) from t to t_k under the current piece (already included in lists)
        if t_k > t:
            dt = t_k - t
            a_cur = accels[-1]
            p, v = p + v * dt + 0.5 * a_cur * dt**2, v + a_cur * dt
            t = t_k
        stopped = accels[-1] == 0.0 and v == 0.0
        a_eff = 0.0 if (v <= 0.0 and a_k <= 0.0) else a_k
        if not (stopped and a_eff == 0.0) or k == 0:
            starts.append(t_k)
            positions.append(p)
            speeds.append(max(v, 0.0))
            accels.append(a_eff)
        v = max(v, 0.0)
        if a_eff < 0.0:
            t_stop = t_k + v / -a_eff
            if t_stop < t_next:
                p = p + v * (t_stop - t_k) + 0.5 * a_eff * (t_stop - t_k) ** 2
                v = 0.0
                t = t_stop
                starts.append(t_stop)
                positions.append(p)
                speeds.append(0.0)
                accels.append(0.0)
    starts_a = np.array(starts)
    # Drop a zero-length history duplicate: the history piece is "before t_start".
    return Track(
        starts=starts_a,
        positions=np.array(positions),
        speeds=np.array(speeds),
        accels=np.array(accels),
        t_ref=t_start,
    )


@dataclass(frozen=True)
class TrackBank:
    """Many tracks padded into arrays, for evaluation at per-track times.

    Attributes
    ----------
    starts, positions, speeds, accels : numpy.ndarray
        Shape ``(G, P)``: piece data of G tracks, padded with ``+inf`` starts.
    t_ref : float
        The run's start (s): the history piece's reference time.
    """

    starts: np.ndarray
    positions: np.ndarray
    speeds: np.ndarray
    accels: np.ndarray
    t_ref: float

    @classmethod
    def from_tracks(cls, tracks: list[Track]) -> TrackBank:
        """Pad ``tracks`` (all with the same ``t_ref``) into one bank."""
        width = max(tr.starts.size for tr in tracks)

        def pad(values, fill):
            out = np.full((len(tracks), width), fill, dtype=float)
            for g, v in enumerate(values):
                out[g, : v.size] = v
            return out

        return cls(
            starts=pad([tr.starts for tr in tracks], np.inf),
            positions=pad([tr.positions for tr in tracks], 0.0),
            speeds=pad([tr.speeds for tr in tracks], 0.0),
            accels=pad([tr.accels for tr in tracks], 0.0),
            t_ref=tracks[0].t_ref,
        )

    def state(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, speed and acceleration of track g at ``t[..., g]`` (later piece at breakpoints)."""
        t = np.asarray(t, dtype=float)
        i = np.sum(self.starts <= t[..., None], axis=-1) - 1
        i = np.maximum(i, 0)
        g = np.arange(self.starts.shape[0])
        g = np.broadcast_to(g, t.shape)
        t0 = np.where(i == 0, self.t_ref, self.starts[g, i])
        dt = t - t0
        a = self.accels[g, i]
        return self.positions[g, i] + self.speeds[g, i] * dt + 0.5 * a * dt**2, self.speeds[g, i] + a * dt, a

    def state_of(
        self, t: np.ndarray, g: np.ndarray, snap: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, speed and acceleration of tracks ``g`` at times ``t`` (both ``(K,)``).

        At a breakpoint the later piece; a time within ``snap`` (s) before one counts as on it.
        """
        t = np.asarray(t, dtype=float)
        starts = self.starts[g]
        i = np.maximum(np.sum(starts <= (t + snap)[:, None], axis=-1) - 1, 0)
        t0 = np.where(i == 0, self.t_ref, starts[np.arange(t.size), i])
        dt = t - t0
        a = self.accels[g, i]
        return self.positions[g, i] + self.speeds[g, i] * dt + 0.5 * a * dt**2, self.speeds[g, i] + a * dt, a

    def next_breakpoint_of(self, t: np.ndarray, g: np.ndarray, snap: float = 0.0) -> np.ndarray:
        """The first breakpoint of track ``g[k]`` later than ``t[k] + snap`` (s; ``inf``: none), shape ``(K,)``."""
        starts = self.starts[g]
        return np.where(starts > (np.asarray(t, dtype=float) + snap)[:, None], starts, np.inf).min(axis=-1)


def scenario_tracks(scenario) -> tuple[Track, Track]:
    """The original leader's and the cut-in vehicle's tracks of a :class:`~sumo_scenarios.scenario.Scenario`.

    Positions are fronts (m) with the follower's front at 0 at ``time.start``.
    """
    s = scenario
    v0 = s.follower_speed
    t0, t1 = s.time.start, s.time.end
    return (
        build_track(s.initial_spacing("leader"), v0 + s.leader.speed_difference, s.leader.accel, t0, t1),
        build_track(s.initial_spacing("cutin"), v0 + s.cutin.speed_difference, s.cutin.accel, t0, t1),
    )


def timing_of(scenario) -> dict:
    """Keyword arguments of the solvers that a scenario fixes: horizon, delay, switch, response."""
    s = scenario
    return {
        "t_start": s.time.start,
        "t_end": s.time.end,
        "delay": s.sensing.delay,
        "switch_time": s.sensing.switch_time,
        "mode": s.response.mode,
        "max_braking": s.response.max_braking,
    }
