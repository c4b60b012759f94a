"""What a batch worker runs: chunks of runs in, outcome rows out.

A *task* is a module-level function ``task(requests) -> rows`` taking a list
of :class:`RunRequest` and returning one dict per request with the request's
``key``, ``status`` (``"ok"``/``"failed"``), ``error`` (text or ``None``),
``wall_time_s`` and, for ``ok`` rows, the outcome (:data:`OUTCOME_FIELDS`),
optionally ``sumo_version`` and ``trajectory`` (a DataFrame). Tasks never
raise for a failing run: they record it and go on.

A *run function* ``run_fn(request) -> dict`` computes one run's outcome and
raises on failure; :func:`run_each` turns it into a task. Both must be
module-level (or :func:`functools.partial` of module-level functions) so
worker processes can import them.

This module is imported by every worker process: it imports neither pyarrow
nor the batch driver, and loads the engines only when a run needs them.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sumo_scenarios.files import scenario_from_dict

__all__ = [
    "OUTCOME_FIELDS",
    "RunRequest",
    "run_each",
    "outcome_fields",
    "analytic_run",
    "analytic_chunk",
    "sumo_run",
    "sumo_chunk",
    "sumo_packed_chunk",
    "worker_environment",
    "worker_initializer",
]

logger = logging.getLogger(__name__)

#: Keys a run function must return.
OUTCOME_FIELDS = ("collision", "ttc", "min_gap", "t_min_gap")

#: libsumo runs one simulation per process: a worker with several threads
#: (a Dask worker started with --nthreads > 1) runs its SUMO runs one at a time.
_SUMO_LOCK = threading.Lock()


@dataclass(frozen=True)
class RunRequest:
    """One run as a worker receives it.

    Attributes
    ----------
    key : str
        The run key.
    engine : str
        ``"analytic"`` or ``"sumo"``.
    scenario : dict
        The fully resolved scenario (scenario-file shape).
    keep_trajectories : bool
        Whether to return the run's trajectories.
    """

    key: str
    engine: str
    scenario: dict[str, Any]
    keep_trajectories: bool = False


def _error_text(exc: BaseException) -> str:
    """``Type: message`` and the innermost frame, on one line."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {frames[-1].filename}:{frames[-1].lineno})" if frames else ""
    message = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {message}{where}"


def outcome_fields(outcome: Any) -> dict[str, Any]:
    """The outcome columns of a :class:`~analysis.engine.outcome.CutInOutcome`."""
    data = outcome.to_json()
    return {k: data[k] for k in OUTCOME_FIELDS}


def run_each(run_fn: Callable[[RunRequest], dict[str, Any]], requests: list[RunRequest]) -> list[dict]:
    """A task that calls ``run_fn`` on each request, recording failures as rows.

    Parameters
    ----------
    run_fn : callable
        ``run_fn(request) -> dict`` with at least :data:`OUTCOME_FIELDS`.
    requests : list of RunRequest

    Returns
    -------
    list of dict
        One row per request, in order.
    """
    rows = []
    for request in requests:
        start = time.perf_counter()
        try:
            out = dict(run_fn(request))
            missing = [k for k in OUTCOME_FIELDS if k not in out]
            if missing:
                raise KeyError(f"run function returned no {', '.join(missing)}")
            row = {"key": request.key, "status": "ok", "error": None, **out}
        except Exception as exc:  # a failing run is a result, not a crash of the batch
            logger.debug("run %s failed", request.key, exc_info=True)
            row = {"key": request.key, "status": "failed", "error": _error_text(exc)}
        row["wall_time_s"] = time.perf_counter() - start
        rows.append(row)
    return rows


def _solution_frame(solution: Any) -> Any:
    import pandas as pd

    columns = (
        "t",
        "follower_position",
        "follower_speed",
        "follower_accel",
        "leader_position",
        "leader_speed",
        "cutin_position",
        "cutin_speed",
        "gap",
    )
    return pd.DataFrame({c: getattr(solution, c) for c in columns})


def analytic_run(request: RunRequest) -> dict[str, Any]:
    """One analytic run (exact solution; trajectories if asked for)."""
    from analysis.engine.exact import evaluate, solve

    scenario = scenario_from_dict(request.scenario)
    out = outcome_fields(evaluate(scenario))
    if request.keep_trajectories:
        out["trajectory"] = _solution_frame(solve(scenario))
    return out


def analytic_chunk(requests: list[RunRequest]) -> list[dict]:
    """Analytic runs, vectorized through :func:`analysis.engine.exact.evaluate_many`.

    When the vectorized call fails (one bad case spoils the chunk) the runs
    are repeated one by one, so only the bad ones are recorded as failed.
    ``wall_time_s`` of a vectorized run is its share of the chunk's time.
    """
    if not requests:
        return []
    from analysis.engine.exact import evaluate_many, solve

    start = time.perf_counter()
    try:
        scenarios = [scenario_from_dict(r.scenario) for r in requests]
        outcomes = evaluate_many(scenarios)
        if len(outcomes) != len(requests):
            raise ValueError(f"evaluate_many returned {len(outcomes)} outcomes for {len(requests)} runs")
    except Exception:
        logger.info("vectorized analytic chunk failed; running its %d runs one by one", len(requests))
        return run_each(analytic_run, requests)
    share = (time.perf_counter() - start) / len(requests)
    rows = []
    for request, scenario, outcome in zip(requests, scenarios, outcomes):
        row = {"key": request.key, "status": "ok", "error": None, **outcome_fields(outcome)}
        if request.keep_trajectories:
            t0 = time.perf_counter()
            try:
                row["trajectory"] = _solution_frame(solve(scenario))
            except Exception as exc:
                row = {"key": request.key, "status": "failed", "error": _error_text(exc)}
            row["wall_time_s"] = share + time.perf_counter() - t0
        else:
            row["wall_time_s"] = share
        rows.append(row)
    return rows


def sumo_run(request: RunRequest) -> dict[str, Any]:
    """One SUMO run through :func:`runner.sumo.simulation.run_cutin` (one at a time per process)."""
    from runner.sumo.simulation import run_cutin

    scenario = scenario_from_dict(request.scenario)
    with _SUMO_LOCK:
        result = run_cutin(scenario)
    out = outcome_fields(result.outcome)
    out["sumo_version"] = result.sumo_version
    if request.keep_trajectories:
        out["trajectory"] = result.trajectories
    return out


def sumo_chunk(requests: list[RunRequest]) -> list[dict]:
    """SUMO runs, one after the other in this worker process."""
    return run_each(sumo_run, requests)


def sumo_packed_chunk(requests: list[RunRequest]) -> list[dict]:
    """SUMO runs packed into shared simulations (:mod:`runner.sumo.packed`), one simulation at a time.

    Consecutive requests that share a :func:`~runner.sumo.packed.pack_key` go into
    one simulation (at most :data:`~runner.sumo.packed.MAX_PACK`). Requests that
    ask for trajectories, whose scenario is invalid, or whose packed
    simulation fails are run one by one with :func:`sumo_run`, so a bad case
    is recorded as failed on its own. ``wall_time_s`` of a packed run is its
    share of its simulation's time.
    """
    from runner.sumo.packed import MAX_PACK, pack_key, run_cutins_packed

    rows: dict[str, dict] = {}
    single: list[RunRequest] = []
    groups: list[tuple[tuple, list[tuple[RunRequest, Any]]]] = []
    for request in requests:
        if request.keep_trajectories:
            single.append(request)
            continue
        try:
            scenario = scenario_from_dict(request.scenario)
            key = pack_key(scenario)
        except Exception:
            single.append(request)
            continue
        if not groups or groups[-1][0] != key or len(groups[-1][1]) >= MAX_PACK:
            groups.append((key, []))
        groups[-1][1].append((request, scenario))
    for _, members in groups:
        start = time.perf_counter()
        try:
            with _SUMO_LOCK:
                packed = run_cutins_packed([scenario for _, scenario in members])
        except Exception as exc:
            logger.info(
                "packed SUMO run of %d cut-ins failed (%s); running them one by one", len(members), exc
            )
            single.extend(request for request, _ in members)
            continue
        share = (time.perf_counter() - start) / len(members)
        for (request, _), run in zip(members, packed):
            rows[request.key] = {
                "key": request.key,
                "status": "ok",
                "error": None,
                **outcome_fields(run.outcome),
                "sumo_version": run.sumo_version,
                "wall_time_s": share,
            }
    for row in run_each(sumo_run, single):
        rows[row["key"]] = row
    return [rows[request.key] for request in requests]


def worker_initializer(driver_pid: int | None = None) -> None:
    """Local pool worker start: Ctrl-C is the driver's (it shuts the pool down); exit with the driver.

    With ``driver_pid`` a daemon thread checks every second that the driver
    process still exists and ends the worker when it does not (a killed
    driver would otherwise leave its workers waiting forever).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if driver_pid is not None:
        threading.Thread(target=_exit_with, args=(driver_pid,), name="driver-watch", daemon=True).start()


def _exit_with(driver_pid: int) -> None:
    while True:
        time.sleep(1.0)
        try:
            os.kill(driver_pid, 0)
        except (ProcessLookupError, PermissionError):  # gone (or its pid reused by another user)
            os._exit(1)


def worker_environment() -> dict[str, str]:
    """Versions seen by a worker (compared with the driver's before a Dask batch)."""
    from runner.sumo.versions import software_version

    return {"software_version": software_version()}
