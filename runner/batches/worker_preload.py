"""Imported by the local pool's fork server (:mod:`runner.batches.worker_start`): the code every worker runs.

Importing it loads the batch tasks, both SUMO runners and libsumo (whose
pyarrow version notice is captured, not printed), so that forked workers
start their first run at once.
"""

from __future__ import annotations

import runner.batches.tasks  # noqa: F401
import runner.sumo.packed  # noqa: F401
import runner.sumo.simulation  # noqa: F401
from runner.sumo.session import import_libsumo

import_libsumo()
