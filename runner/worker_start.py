"""Where the local pool's worker processes come from: a fork server with the worker code loaded.

A spawned worker starts a fresh interpreter and imports numpy, the engines
and libsumo (~0.45 s on the development machine) before its first run, and
every batch pays that again. Instead the local pool forks its workers from
multiprocessing's *fork server*: one process, started once per driver
process with :data:`PRELOAD` imported, that forks a worker in a few
milliseconds whenever a pool needs one. The server is a fresh interpreter
(started like a spawned process, with this process's ``sys.path``), has no
threads of the driver and never starts a simulation, so forking it is safe
and every worker still runs its own libsumo simulation.

:func:`start_worker_server` starts it without waiting for its imports:
``cutin-acc batch`` calls it first, so that the server loads the worker code
while the command imports its own modules. Where the platform has no fork
server (Windows) the pool spawns its workers.
"""

from __future__ import annotations

import multiprocessing
from multiprocessing.context import BaseContext

__all__ = ["PRELOAD", "start_worker_server", "worker_context"]

#: Modules the fork server imports once for every worker it forks.
PRELOAD = ["runner.worker_preload"]


def worker_context() -> BaseContext:
    """The multiprocessing context of the local pool: the fork server (started if needed), else spawn."""
    if "forkserver" not in multiprocessing.get_all_start_methods():  # pragma: no cover - Windows
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(PRELOAD)
    return context


def start_worker_server() -> None:
    """Start the fork server now (it loads :data:`PRELOAD` in the background); a no-op if running."""
    context = worker_context()
    if context.get_start_method() == "forkserver":
        from multiprocessing import forkserver

        forkserver.ensure_running()
