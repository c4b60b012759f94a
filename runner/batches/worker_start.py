"""How the local pool's worker processes start: spawned, or forked from a fork server.

A spawned worker starts a fresh interpreter and imports numpy, the engines
and libsumo (~0.45 s on the development machine) before its first run, and
every batch pays that again. With ``start_method="forkserver"`` the pool
forks its workers from multiprocessing's *fork server* instead: one process,
started once per driver process with :data:`PRELOAD` imported, that forks a
ready worker in a few milliseconds. The server is a fresh interpreter that
has imported nothing but the worker code (its only other threads are
OpenBLAS's, which handles fork) and never starts a simulation, so every
worker still runs its own libsumo simulation.

The fork server keeps the environment variables and the code of the moment
it started, for the whole life of the driver process. ``cutin-acc batch``
(one batch per process) therefore uses it and starts it before importing the
driver, so that it loads the worker code while the command imports its own;
:func:`runner.batches.driver.run_batch` spawns by default, so that a notebook that
changes code or the environment between batches gets fresh workers.

Used only on Linux with Python >= 3.11: the server must be started with the
driver's import path (``PYTHONSAFEPATH`` keeps the current folder out of
it; Python 3.11's fork server ignores the path it is handed), and on macOS
forking processes with system frameworks loaded is what CPython avoids.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
from multiprocessing.context import BaseContext

__all__ = ["PRELOAD", "START_METHODS", "start_worker_server", "worker_context", "fork_server_available"]

#: Modules the fork server imports once for every worker it forks.
PRELOAD = ["runner.batches.worker_preload"]
#: Accepted ``start_method`` values.
START_METHODS = ("spawn", "forkserver")


def fork_server_available() -> bool:
    """Whether the fork server is used here (Linux, Python >= 3.11); elsewhere workers are spawned."""
    return (
        sys.platform.startswith("linux")
        and sys.version_info >= (3, 11)
        and "forkserver" in multiprocessing.get_all_start_methods()
    )


def worker_context(start_method: str = "spawn") -> BaseContext:
    """The multiprocessing context for the local pool (the fork server started if needed)."""
    if start_method not in START_METHODS:
        raise ValueError(f"start_method must be one of {START_METHODS}, got {start_method!r}")
    if start_method == "spawn" or not fork_server_available():
        return multiprocessing.get_context("spawn")
    start_worker_server()
    return multiprocessing.get_context("forkserver")


def start_worker_server() -> None:
    """Start the fork server now, with this process's import path; it loads :data:`PRELOAD` in the background.

    A no-op if it runs already, or where it is not used. The server starts
    with Ctrl-C ignored (the driver handles it and shuts the pool down), so an
    interrupt during its imports prints no traceback.
    """
    if not fork_server_available():
        return
    from multiprocessing import forkserver

    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(PRELOAD)
    path = os.pathsep.join(os.path.abspath(p) if p else os.getcwd() for p in sys.path)
    saved = {key: os.environ.get(key) for key in ("PYTHONPATH", "PYTHONSAFEPATH")}
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
    try:
        os.environ["PYTHONPATH"] = path
        os.environ["PYTHONSAFEPATH"] = "1"
        forkserver.ensure_running()
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, previous)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
