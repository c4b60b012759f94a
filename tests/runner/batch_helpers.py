"""Run functions for the batch tests: real, trivial, importable by worker processes.

They stand in for an engine where a test is about the batch machinery
(scheduling, failures, resume), not about a cut-in's physics.
"""

from __future__ import annotations

import os
import signal
import time

from runner.batches.tasks import RunRequest

__all__ = ["toy_run", "failing_run", "dying_run", "slow_run", "FAILING_DELAY"]

#: Runs with this sensing delay fail (failing_run) or kill their worker (dying_run).
FAILING_DELAY = 0.2


def toy_run(request: RunRequest) -> dict:
    """A deterministic toy outcome of the sensing delay and anticipation.

    Collision when the switch time θ - φ exceeds 0.15 s, TTC 1 s + θ, a gap
    that shrinks with θ: enough structure for the report's grouping.
    """
    sensing = request.scenario["sensing"]
    switch = sensing["delay"] - sensing["anticipation"]
    collision = switch > 0.15
    return {
        "collision": collision,
        "ttc": 1.0 + sensing["delay"] if collision else None,
        "min_gap": 5.0 - 20.0 * switch,
        "t_min_gap": 1.0 + sensing["delay"],
    }


def failing_run(request: RunRequest) -> dict:
    """:func:`toy_run`, raising for runs with delay :data:`FAILING_DELAY`."""
    if request.scenario["sensing"]["delay"] == FAILING_DELAY:
        raise RuntimeError(f"injected failure for delay {FAILING_DELAY}")
    return toy_run(request)


def dying_run(request: RunRequest) -> dict:
    """:func:`toy_run`, killing its own worker process for delay :data:`FAILING_DELAY`."""
    if request.scenario["sensing"]["delay"] == FAILING_DELAY:
        os.kill(os.getpid(), signal.SIGKILL)
    return toy_run(request)


def slow_run(request: RunRequest) -> dict:
    """:func:`toy_run` taking 20 ms (so a test can kill a batch in the middle)."""
    time.sleep(0.02)
    return toy_run(request)
