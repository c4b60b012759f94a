"""The one SUMO stepping core: the scripted cut-in runs (single and packed) and ``plug``.

A scripted run (:func:`runner.sumo.simulation.run_cutin`, :func:`runner.sumo.packed.run_cutins_packed`)
walks a fixed step grid: at every state ``k`` it records what it measures,
collects SUMO's collisions, and (before the last state) lets the controller
and the scripted manoeuvres act, steps SUMO and checks that no vehicle left
the road. :func:`drive_steps` is that loop, written once; the caller passes
what it records and what acts. ``plug`` (:mod:`runner.sumo.plug`) walks a user's
configuration until it ends, with the same step (:func:`step_function`) and
the same collision reads. The libsumo fast path (SWIG functions without
the Python wrapper, :func:`runner.sumo.session.fast_call`, and the step without
libsumo's listener bookkeeping, :func:`step_function`) is decided here and in
:mod:`runner.sumo.session`, nowhere else.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from runner.sumo.session import fast_call, raw_libsumo

__all__ = ["SumoCollision", "step_function", "drive_steps"]


@dataclass(frozen=True)
class SumoCollision:
    """A collision SUMO reported.

    Attributes
    ----------
    time : float
        Paper time (s) of the step in which SUMO detected it.
    collider, victim : str
        SUMO ids (the collider is the vehicle behind).
    kind : str
        SUMO's collision type (``collision``, ``frontal``, ``side``, ...).
    """

    time: float
    collider: str
    victim: str
    kind: str


def step_function(conn: Any) -> Callable[[], Any]:
    """``simulationStep`` of ``conn``; under libsumo without its step-listener bookkeeping.

    No run of this package registers a step listener, so libsumo's SWIG
    ``simulation_step(0.0)`` does the same step as the wrapper's
    ``simulationStep()`` without the wrapper's Python work.
    """
    raw = raw_libsumo(conn)
    if raw is not None:
        return lambda: raw.simulation_step(0.0)
    return conn.simulationStep


def drive_steps(
    conn: Any,
    times: Sequence[float],
    record: Callable[[int], None],
    act: Callable[[int], None],
    left_the_road: Callable[[float], BaseException],
) -> list[SumoCollision]:
    """Walk the states ``times[0] .. times[-1]`` of a started simulation.

    For every state ``k``: ``record(k)``, then SUMO's collisions of that state;
    before the last state also ``act(k)`` (the controller and the manoeuvres
    command state ``k + 1``), one SUMO step, and the arrival check: a vehicle
    that arrived left the road, and ``left_the_road(times[k + 1])`` is raised.

    Parameters
    ----------
    conn : libsumo or traci connection
    times : sequence of float
        Paper times (s) of the states, one SUMO step apart.
    record, act : callable
        Called with the state index.
    left_the_road : callable
        Builds the error raised when a vehicle arrived.

    Returns
    -------
    list of SumoCollision
        Every collision SUMO reported, with the paper time of its state.
    """
    step = step_function(conn)
    get_collisions = fast_call(conn, "simulation", "getCollisions")
    get_arrived = fast_call(conn, "simulation", "getArrivedNumber")
    times = list(times)
    collisions: list[SumoCollision] = []
    last = len(times) - 1
    for k in range(last + 1):
        record(k)
        for c in get_collisions():
            collisions.append(SumoCollision(float(times[k]), c.collider, c.victim, c.type))
        if k == last:
            break
        act(k)
        step()
        if get_arrived():
            raise left_the_road(times[k + 1])
    return collisions
