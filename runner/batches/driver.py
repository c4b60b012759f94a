"""Run a sweep headless: a local process pool or a Dask cluster, resumable Parquet results.

:func:`run_batch` expands a :class:`~sumo_scenarios.sweep.SweepSpec` into
runs, skips those already in the results folder (``resume``), groups the rest
into chunks (large ones for the vectorized analytic engine, small ones for
SUMO) and sends them to

* a local :class:`concurrent.futures.ProcessPoolExecutor` of ``jobs``
  processes, spawned or (``start_method="forkserver"``, what ``cutin-acc
  batch`` uses) forked from a fork server that has the worker code loaded
  (:mod:`runner.batches.worker_start`); no worker inherits the driver's state or a
  libsumo session; or
* a Dask distributed cluster (``scheduler`` address, or a
  :class:`distributed.Client`).

Every worker process runs one SUMO simulation at a time (libsumo allows one
per process). Finished rows are collected by this process and written to the
results folder (:mod:`runner.batches.store`) every few seconds, each part
atomically; an interrupt flushes what has finished before it propagates.

Failures never stop the batch:

* a run that raises (SUMO error, invalid input) is a row with status
  ``failed`` and the error text;
* a combination of axis values that is no valid scenario is a ``failed`` row
  without being run;
* a worker process that dies (crash, kill, out of memory) loses only the
  chunks in flight. On the local pool every run of those chunks becomes a
  *suspect* and is retried alone (nothing else in flight, so a death is
  attributable); a run that takes its worker down alone
  :data:`MAX_WORKER_DEATHS` times is recorded as failed, the rest go on. On
  Dask the scheduler retries first (``allowed-failures``); a chunk it gives up
  on (``KilledWorker``) is split into single runs, and a single run it gives
  up on is recorded as failed.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import math
import os
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Protocol

import pandas as pd

from analysis.engine.outcome import finite_or_none
from runner.batches.plug import PLUG_ENGINE, plug_chunk
from runner.batches.store import ResultsFolder, results_schema
from runner.batches.tasks import (
    RunRequest,
    analytic_chunk,
    sumo_chunk,
    sumo_packed_chunk,
    worker_environment,
    worker_initializer,
)
from runner.batches.worker_start import START_METHODS, worker_context
from runner.sumo.versions import software_version, software_versions
from sumo_scenarios.sweep import RunSpec, SweepSpec, input_columns, iter_runs, spec_fingerprint

__all__ = [
    "DEFAULT_TASKS",
    "DEFAULT_CHUNK_SIZES",
    "UNPACKED_SUMO_TASK",
    "UNPACKED_SUMO_CHUNK",
    "MAX_WORKER_DEATHS",
    "MAX_FLUSH_INTERVAL_S",
    "BatchError",
    "BatchProgress",
    "BatchSummary",
    "run_batch",
    "default_jobs",
]

logger = logging.getLogger(__name__)

#: The task run for each engine's chunks (see :mod:`runner.batches.tasks`): SUMO
#: runs are packed into shared simulations (:mod:`runner.sumo.packed`), which the
#: test suite checks gives the single-run outcomes exactly.
DEFAULT_TASKS: dict[str, Callable[[list[RunRequest]], list[dict]]] = {
    "analytic": analytic_chunk,
    "sumo": sumo_packed_chunk,
    PLUG_ENGINE: plug_chunk,
}
#: The SUMO task with ``packing=False``: one simulation per run.
UNPACKED_SUMO_TASK = sumo_chunk
#: Largest chunk per engine: vectorized analytic runs and packed SUMO runs go
#: in large chunks; chunks are also cut to at least four per worker, to balance
#: the load. One packed simulation could hold 256 cut-ins, but 100 per
#: simulation was measured faster per run (2.25 against 2.37 ms with 200;
#: ``python benchmarks/batch.py --modes packed [--pack-size 200]``).
DEFAULT_CHUNK_SIZES = {"analytic": 2000, "sumo": 100, PLUG_ENGINE: 1}
#: Largest SUMO chunk without packing (little is lost when a worker dies).
UNPACKED_SUMO_CHUNK = 25
#: A run that took its worker process down this many times, running alone, is recorded as failed.
MAX_WORKER_DEATHS = 2
_MANIFEST_FORMAT = "cutin-acc batch results 1"


class BatchError(Exception):
    """The batch cannot start or go on (folder in use, scheduler unreachable, ...)."""


class BatchProgress(Protocol):
    """What :func:`run_batch` reports progress to (the command line's progress bar)."""

    def start(self, total: int, already_done: int) -> None:
        """``total`` runs to do now; ``already_done`` were found finished."""

    def advance(self, n_ok: int, n_failed: int) -> None:
        """Runs finished since the last call."""


@dataclass(frozen=True)
class BatchSummary:
    """What a batch did.

    Attributes
    ----------
    out_dir : Path
    n_runs : int
        Runs in the sweep.
    n_skipped : int
        Runs found finished (``resume``) and not run again.
    n_ok, n_failed : int
        Runs finished in this session, by status.
    wall_time_s : float
        Duration of this session (s).
    results : pandas.DataFrame
        The whole results table (every session), one row per run.
    axes : list of str
        Results columns of the scenario axes, in sweep order.
    backend : dict
        Where the runs went (``{"backend": "local", "jobs": 2}`` or the scheduler).
    """

    out_dir: Path
    n_runs: int
    n_skipped: int
    n_ok: int
    n_failed: int
    wall_time_s: float
    results: pd.DataFrame = field(repr=False)
    axes: list[str]
    backend: dict[str, Any]

    @property
    def runs_per_s(self) -> float:
        """Runs finished per second in this session."""
        return (self.n_ok + self.n_failed) / self.wall_time_s if self.wall_time_s > 0 else math.nan


def default_jobs() -> int:
    """Worker processes of the local pool when ``--jobs`` is not given: the usable CPUs."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


# --------------------------------------------------------------------------- backends


class _WorkerLost(Exception):
    """The worker process running a chunk died."""


class _LocalPool:
    """``jobs`` worker processes (concurrent.futures), spawned or from the fork server."""

    def __init__(self, jobs: int, start_method: str = "spawn") -> None:
        self.jobs = jobs
        self.generation = 0
        self.start_method = start_method
        self._executor = self._new_executor()

    def _new_executor(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(
            max_workers=self.jobs,
            mp_context=worker_context(self.start_method),
            initializer=worker_initializer,
            initargs=(os.getpid(),),
        )

    def describe(self) -> dict[str, Any]:
        return {"backend": "local", "jobs": self.jobs}

    def slots(self) -> int:
        return self.jobs

    def submit(self, task: Callable, requests: list[RunRequest], name: str) -> cf.Future:
        """Submit one chunk; on a pool a dying worker has just broken, a future holding that error.

        The chunk then goes the way of the chunks that were running (:meth:`result` raises
        :class:`_WorkerLost`, the pool is replaced, the runs are retried) instead of the
        breakage escaping from the submission.
        """
        try:
            return self._executor.submit(task, requests)
        except cf.process.BrokenProcessPool as exc:
            future: cf.Future = cf.Future()
            future.set_exception(exc)
            return future

    def wait(self, futures: Iterable, timeout: float) -> set:
        done, _ = cf.wait(list(futures), timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return done

    def result(self, future: cf.Future) -> list[dict]:
        try:
            return future.result()
        except cf.process.BrokenProcessPool as exc:
            raise _WorkerLost(f"worker process died ({exc})") from None

    def recover(self, generation: int) -> None:
        """Replace a broken pool (once per breakage)."""
        if generation == self.generation:
            logger.warning("a worker process died; starting a new pool")
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = self._new_executor()
            self.generation += 1

    def close(self) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)


def _check_scheduler_address(address: str) -> None:
    """Refuse a malformed or unresolvable Dask scheduler address at once.

    ``distributed.Client`` takes a malformed address (no port, an unknown
    scheme) only to fail and then block a minute closing itself.
    """
    from distributed.comm import resolve_address

    try:
        resolve_address(address)
    except ValueError as exc:
        raise BatchError(
            f"{address!r} is not a Dask scheduler address ({exc}); give one like tcp://head-node:8786"
        ) from None
    except OSError as exc:
        raise BatchError(f"cannot resolve the Dask scheduler address {address!r}: {exc}") from None


class _DaskPool:
    """A Dask distributed cluster: a scheduler address or a connected client."""

    generation = 0

    def __init__(
        self, scheduler: Any, connect_timeout_s: float = 30.0, worker_timeout_s: float = 60.0
    ) -> None:
        import distributed

        self._distributed = distributed
        self._own_client = not isinstance(scheduler, distributed.Client)
        if self._own_client:
            try:
                self.client = distributed.Client(scheduler, timeout=connect_timeout_s, set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                raise BatchError(f"cannot reach the Dask scheduler at {scheduler!r}: {exc}") from None
        else:
            self.client = scheduler
        self.address = self.client.scheduler.address
        try:
            self.client.wait_for_workers(1, timeout=worker_timeout_s)
        except TimeoutError:
            self.close()
            raise BatchError(
                f"the Dask scheduler at {self.address} has no workers after {worker_timeout_s:.0f} s; "
                "start some with: dask worker " + self.address + " --nthreads 1"
            ) from None
        self._check_workers()

    def _check_workers(self) -> None:
        mine = software_version()
        seen = self.client.run(worker_environment)
        wrong = {w: env["software_version"] for w, env in seen.items() if env["software_version"] != mine}
        if wrong:
            worker, version = next(iter(wrong.items()))
            self.close()
            raise BatchError(
                f"Dask worker {worker} runs cutin-acc {version}, this driver {mine}; "
                "install the same version on every worker"
            )

    def describe(self) -> dict[str, Any]:
        return {"backend": "dask", "scheduler": self.address, "threads": self.slots()}

    def slots(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def submit(self, task: Callable, requests: list[RunRequest], name: str):
        return self.client.submit(task, requests, key=name, pure=False, retries=0)

    def wait(self, futures: Iterable, timeout: float) -> set:
        futures = list(futures)
        try:
            with self.client.as_current():
                done, _ = self._distributed.wait(futures, timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return set()
        return set(done)

    def result(self, future) -> list[dict]:
        try:
            return future.result()
        except self._distributed.KilledWorker as exc:
            raise _WorkerLost(f"Dask gave up after its workers died running it ({exc})") from None
        except (cf.CancelledError, self._distributed.client.FutureCancelledError) as exc:
            raise BatchError(f"lost the Dask cluster at {self.address}: {exc}") from None

    def recover(self, generation: int) -> None:
        """Dask replaces dead workers itself."""

    def close(self) -> None:
        if self._own_client:
            self.client.close()


class _Idle:
    """No backend: every run of the sweep is already done."""

    generation = 0

    def describe(self) -> dict[str, Any]:
        return {"backend": "none"}

    def slots(self) -> int:
        return 1

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------- chunks


@dataclass
class _Chunk:
    engine: str
    runs: list[RunSpec]
    suspect: bool = False  # retried after a worker death: runs alone (local pool)
    deaths: int = 0  # deaths of its worker while it ran alone
    generation: int = 0
    serial: int = 0
    alone: bool = False


def _chunks(runs: Iterator[RunSpec], sizes: dict[str, int]) -> Iterator[_Chunk]:
    """Consecutive runs of one engine, at most ``sizes[engine]`` per chunk."""
    current: list[RunSpec] = []
    for run in runs:
        if current and (run.engine != current[0].engine or len(current) >= sizes[current[0].engine]):
            yield _Chunk(current[0].engine, current)
            current = []
        current.append(run)
    if current:
        yield _Chunk(current[0].engine, current)


def _chunk_sizes(spec: SweepSpec, n_todo: int, slots: int, limits: dict[str, int]) -> dict[str, int]:
    """Chunk size per engine: ~4 chunks per worker slot for balance, within the limits.

    Runs that differ only in parameter set and seed are consecutive in the
    expansion and share one vectorized analytic call or one packed SUMO
    simulation; the size is a whole number of such groups when one fits.
    """
    per_slot = max(1, math.ceil(n_todo / max(1, 4 * slots)))
    group = len(spec.seeds) * (len(spec.catalogue.indices) if spec.catalogue is not None else 1)
    sizes = {}
    for engine in spec.engines:
        size = max(1, min(limits[engine], per_slot))
        if group <= limits[engine]:
            size = min(limits[engine] // group, max(1, round(size / group))) * group
        sizes[engine] = size
    return sizes


# --------------------------------------------------------------------------- writer


#: The flush interval grows with the batch's age (a tenth of it) up to this (s), so that a
#: long batch does not write thousands of tiny parts.
MAX_FLUSH_INTERVAL_S = 30.0


class _Writer:
    """Buffers finished rows and writes them as atomic parts.

    Rows are written when ``max_rows`` are buffered, or when the oldest is
    ``interval`` old: ``interval_s`` at first, a tenth of the batch's age
    later, at most :data:`MAX_FLUSH_INTERVAL_S`.
    """

    def __init__(self, folder: ResultsFolder, schema, session: int, interval_s: float, max_rows: int):
        self.folder = folder
        self.schema = schema
        self.session = session
        self.min_interval_s = interval_s
        self.max_rows = max_rows
        self.rows: list[dict] = []
        self.trajectories: dict[str, list[pd.DataFrame]] = {}
        self.serial = 0
        self.started = self.last = time.monotonic()

    @property
    def interval_s(self) -> float:
        age = time.monotonic() - self.started
        return max(self.min_interval_s, min(MAX_FLUSH_INTERVAL_S, 0.1 * age))

    def add(self, row: dict[str, Any], trajectory: pd.DataFrame | None) -> None:
        self.rows.append(row)
        if trajectory is not None:
            frame = trajectory.copy()
            frame.insert(0, "key", row["key"])
            self.trajectories.setdefault(row["engine"], []).append(frame)

    def maybe_flush(self) -> None:
        if len(self.rows) >= self.max_rows or (self.rows and time.monotonic() - self.last >= self.interval_s):
            self.flush()

    def flush(self) -> None:
        self.last = time.monotonic()
        if not self.rows:
            return
        name = f"part-{self.session:03d}-{self.serial:06d}.parquet"
        self.folder.write_part(name, self.rows, self.schema, self.trajectories)
        logger.debug("wrote %s (%d rows)", name, len(self.rows))
        self.serial += 1
        self.rows = []
        self.trajectories = {}


# --------------------------------------------------------------------------- driver


def _runs_of(spec) -> Iterator[RunSpec]:
    """The runs of a sweep file's spec, or of a spec that expands itself (:class:`runner.batches.plug.PlugSweep`)."""
    return spec.runs() if hasattr(spec, "runs") else iter_runs(spec)


def _fingerprint_of(spec) -> str:
    return spec.fingerprint() if hasattr(spec, "fingerprint") else spec_fingerprint(spec)


def _input_columns_of(spec) -> list[tuple[str, str]]:
    return spec.input_columns() if hasattr(spec, "input_columns") else input_columns(spec)


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _prepare_manifest(folder: ResultsFolder, spec: SweepSpec, fingerprint: str, resume: bool) -> dict:
    if folder.exists():
        if not resume:
            raise BatchError(
                f"{folder.root} already holds batch results; pass --resume to continue them "
                "or choose another --out"
            )
        manifest = folder.read_manifest()
        if not hasattr(spec, "fingerprint") and manifest.get("fingerprint") == spec_fingerprint(
            spec, normalise_numbers=False
        ):
            manifest["fingerprint"] = fingerprint  # a folder of cutin-acc <= 0.2.0: same sweep, older key
        if manifest.get("fingerprint") != fingerprint:
            raise BatchError(
                f"{folder.root} holds the results of another sweep "
                f"({manifest.get('sweep', {}).get('name')!r}, fingerprint {manifest.get('fingerprint')}); "
                f"--resume needs the same sweep (fingerprint {fingerprint})"
            )
        folder.clean()
        return manifest
    if folder.root.exists() and any(folder.root.iterdir()):
        raise BatchError(f"{folder.root} is not empty and holds no batch results; choose another --out")
    columns = _input_columns_of(spec)
    return {
        "format": _MANIFEST_FORMAT,
        "fingerprint": fingerprint,
        "sweep": spec.describe(),
        "sweep_source": spec.source_text,
        "inputs": [{"column": c, "kind": k} for c, k in columns],
        "axes": [a.key for a in spec.axes],
        "software": software_versions(),
        "sumo_version": None,
        "sessions": [],
    }


def _row(run: RunSpec, out: dict[str, Any], version: str) -> dict[str, Any]:
    ok = out.get("status") == "ok"
    return {
        "key": run.key,
        "case_key": run.case_key,
        "run_index": run.index,
        "engine": run.engine,
        **run.inputs,
        "collision": bool(out["collision"]) if ok else None,
        "ttc": finite_or_none(out.get("ttc")) if ok else None,
        "min_gap": finite_or_none(out.get("min_gap")) if ok else None,
        "t_min_gap": finite_or_none(out.get("t_min_gap")) if ok else None,
        "status": "ok" if ok else "failed",
        "error": None if ok else str(out.get("error") or "unknown error"),
        "wall_time_s": finite_or_none(out.get("wall_time_s")),
        "software_version": version,
        "sumo_version": out.get("sumo_version"),
    }


def _failed(run: RunSpec, error: str) -> dict[str, Any]:
    return {"key": run.key, "status": "failed", "error": error, "wall_time_s": 0.0}


def run_batch(
    spec: SweepSpec,
    out_dir: str | Path,
    *,
    jobs: int | None = None,
    scheduler: Any = None,
    resume: bool = False,
    tasks: dict[str, Callable[[list[RunRequest]], list[dict]]] | None = None,
    chunk_sizes: dict[str, int] | None = None,
    progress: BatchProgress | None = None,
    flush_interval_s: float = 2.0,
    max_part_rows: int = 20_000,
    connect_timeout_s: float = 30.0,
    packing: bool = True,
    start_method: str = "spawn",
) -> BatchSummary:
    """Run every run of ``spec`` not yet in ``out_dir``.

    Parameters
    ----------
    spec : SweepSpec
    out_dir : str or Path
        Results folder; created if missing. Without ``resume`` it must be
        empty or missing.
    jobs : int, optional
        Local worker processes (default :func:`default_jobs`); not with ``scheduler``.
    scheduler : str or distributed.Client, optional
        A Dask scheduler address (``tcp://host:8786``) or client.
    resume : bool
        Continue the batch in ``out_dir``: skip runs with a row (ok or
        failed). The sweep must be the same (same fingerprint).
    tasks : dict, optional
        Engine name to task (see :mod:`runner.batches.tasks`); default
        :data:`DEFAULT_TASKS`. Tasks must be importable module-level functions.
    chunk_sizes : dict, optional
        Largest chunk per engine; default :data:`DEFAULT_CHUNK_SIZES`.
    progress : BatchProgress, optional
    flush_interval_s : float
        Finished rows are written this often (s) at first; the interval grows
        to a tenth of the batch's age, at most :data:`MAX_FLUSH_INTERVAL_S`. A
        killed driver loses at most one interval of finished work (an
        interrupt loses none).
    max_part_rows : int
        Rows per Parquet part at most.
    connect_timeout_s : float
        How long to try to reach the Dask scheduler (s).
    packing : bool
        Pack SUMO runs that share time grid, sensing and response into shared
        simulations (default); ``False``: one simulation per run.
    start_method : {"spawn", "forkserver"}
        How the local pool's workers start (:mod:`runner.batches.worker_start`):
        spawned (default: fresh interpreters that see the current code and
        environment) or forked in milliseconds from a fork server that keeps
        the code and environment of its first start (``cutin-acc batch``).

    Returns
    -------
    BatchSummary

    Raises
    ------
    BatchError
        The folder holds other results, the scheduler is unreachable, ...
    KeyboardInterrupt
        After writing every finished row.
    """
    if jobs is not None and scheduler is not None:
        raise BatchError("give either jobs (a local pool) or a Dask scheduler, not both")
    if jobs is not None and not jobs >= 1:
        raise BatchError(f"jobs must be >= 1, got {jobs!r}")
    if start_method not in START_METHODS:
        raise BatchError(f"start_method must be one of {START_METHODS}, got {start_method!r}")
    if isinstance(scheduler, str):
        _check_scheduler_address(scheduler)
    defaults = dict(DEFAULT_TASKS)
    limits = dict(DEFAULT_CHUNK_SIZES)
    if not packing:
        defaults["sumo"] = UNPACKED_SUMO_TASK
        limits["sumo"] = UNPACKED_SUMO_CHUNK
    tasks = {**defaults, **(tasks or {})}
    limits.update(chunk_sizes or {})
    started = time.monotonic()
    runs = _runs_of(spec)  # validates every combination before the folder is touched
    folder = ResultsFolder(out_dir)
    fingerprint = _fingerprint_of(spec)
    manifest = _prepare_manifest(folder, spec, fingerprint, resume)
    done = folder.finished_keys() if folder.exists() else set()
    n_todo = spec.n_runs - len(done)

    if n_todo == 0:
        backend = _Idle()
    elif scheduler is None:
        backend = _LocalPool(jobs or default_jobs(), start_method)
    else:
        backend = _DaskPool(scheduler, connect_timeout_s)
    session_backend = backend.describe()
    session = {
        "started": _now(),
        "finished": None,
        "status": "running",
        "resume": bool(resume),
        **session_backend,
        "software_version": software_version(),
        "skipped": len(done),
        "ok": 0,
        "failed": 0,
    }
    manifest["sessions"].append(session)
    folder.write_manifest(manifest)
    writer = _Writer(
        folder,
        results_schema(_input_columns_of(spec)),
        len(manifest["sessions"]) - 1,
        flush_interval_s,
        max_part_rows,
    )
    if progress is not None:
        progress.start(n_todo, len(done))
    counts = {"ok": 0, "failed": 0}
    version = software_version()

    def record(run: RunSpec, out: dict[str, Any]) -> None:
        row = _row(run, out, version)
        writer.add(row, out.get("trajectory") if row["status"] == "ok" else None)
        counts[row["status"]] += 1
        if row["sumo_version"] and not manifest["sumo_version"]:
            manifest["sumo_version"] = row["sumo_version"]

    try:
        pending = (r for r in runs if r.key not in done)
        _execute(backend, spec, pending, n_todo, tasks, limits, record, writer, progress, counts)
        session["status"] = "finished"
    except KeyboardInterrupt:
        session["status"] = "interrupted"
        raise
    except BaseException:
        session["status"] = "error"
        raise
    finally:
        try:
            writer.flush()
        finally:
            backend.close()
            session.update(finished=_now(), ok=counts["ok"], failed=counts["failed"])
            folder.write_manifest(manifest)
    return BatchSummary(
        out_dir=folder.root,
        n_runs=spec.n_runs,
        n_skipped=len(done),
        n_ok=counts["ok"],
        n_failed=counts["failed"],
        wall_time_s=time.monotonic() - started,
        results=folder.read() if folder.result_parts() else pd.DataFrame(),
        axes=[a.key for a in spec.axes],
        backend=session_backend,
    )


def _execute(
    backend,
    spec: SweepSpec,
    pending: Iterator[RunSpec],
    n_todo: int,
    tasks: dict[str, Callable],
    limits: dict[str, int],
    record: Callable[[RunSpec, dict], None],
    writer: _Writer,
    progress: BatchProgress | None,
    counts: dict[str, int],
) -> None:
    """Keep the workers busy with chunks until every pending run has a row."""
    sizes = _chunk_sizes(spec, n_todo, backend.slots(), limits)
    keep = spec.keep == "trajectories"
    retry: deque[_Chunk] = deque()
    in_flight: dict[Any, _Chunk] = {}
    serial = 0
    reported = dict(counts)

    def report() -> None:
        if progress is not None and counts != reported:
            progress.advance(counts["ok"] - reported["ok"], counts["failed"] - reported["failed"])
            reported.update(counts)

    def runnable(chunks: Iterator[_Chunk]) -> Iterator[_Chunk]:
        """Chunks with the invalid combinations recorded (and removed) on the way."""
        for chunk in chunks:
            valid = []
            for run in chunk.runs:
                if run.error is None:
                    valid.append(run)
                else:
                    record(run, _failed(run, f"invalid combination of axis values: {run.error}"))
            if valid:
                chunk.runs = valid
                yield chunk

    source = runnable(_chunks(pending, sizes))
    window = 2 * backend.slots()
    isolate = isinstance(backend, _LocalPool)

    def next_chunk() -> _Chunk | None:
        if any(c.suspect for c in in_flight.values()):
            return None  # a suspect runs alone
        if retry and (retry[0].suspect and isolate):
            return None if in_flight else retry.popleft()
        if len(in_flight) >= window:
            return None
        return retry.popleft() if retry else next(source, None)

    while True:
        while (chunk := next_chunk()) is not None:
            requests = [RunRequest(r.key, r.engine, r.scenario_dict(spec.base), keep) for r in chunk.runs]
            chunk.generation = backend.generation
            chunk.alone = not in_flight
            chunk.serial = serial
            serial += 1
            name = f"cutin-acc-{chunk.engine}-{chunk.runs[0].key}-{chunk.serial}"
            in_flight[backend.submit(tasks[chunk.engine], requests, name)] = chunk
        report()
        writer.maybe_flush()
        if not in_flight:
            break
        for future in backend.wait(in_flight, timeout=min(1.0, writer.interval_s)):
            chunk = in_flight.pop(future)
            try:
                rows = backend.result(future)
            except _WorkerLost as exc:
                backend.recover(chunk.generation)
                _retry_or_fail(chunk, str(exc), isolate, retry, record)
                continue
            except BatchError:
                raise
            except Exception as exc:  # the task itself could not run (import error on a worker, ...)
                message = f"task failed on the worker: {type(exc).__name__}: {exc}"
                for run in chunk.runs:
                    record(run, _failed(run, message))
                continue
            by_key = {row.get("key"): row for row in rows}
            for run in chunk.runs:
                record(run, by_key.get(run.key) or _failed(run, "the task returned no row for this run"))
        if not isolate:
            window = 2 * backend.slots()
    report()


def _retry_or_fail(
    chunk: _Chunk,
    error: str,
    isolate: bool,
    retry: deque[_Chunk],
    record: Callable[[RunSpec, dict], None],
) -> None:
    """A chunk whose worker died: retry its runs one by one, fail a run that is the cause."""
    if len(chunk.runs) > 1:
        retry.extend(_Chunk(chunk.engine, [run], suspect=isolate) for run in chunk.runs)
        return
    (run,) = chunk.runs
    deaths = chunk.deaths + (1 if chunk.alone else 0)
    if not isolate or deaths >= MAX_WORKER_DEATHS:
        times = "" if not isolate else f"; its worker process died {deaths} times running it alone"
        record(run, _failed(run, f"{error}{times}"))
    else:
        retry.append(_Chunk(chunk.engine, [run], suspect=True, deaths=deaths))
