"""How batch workers start: the fork server of `cutin-acc batch` (runner/batches/worker_start.py), in fresh processes."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from runner.batches.store import ResultsFolder
from runner.batches.worker_start import fork_server_available

REPO = Path(__file__).resolve().parents[2]

SWEEP = """
name = "decoy"
engines = ["sumo"]
[base]
scenario = "aggressive"
[axes]
sensing.delay = [0.0, 0.3]
"""


def _cli(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """The command line in a fresh interpreter whose current folder is ``cwd``.

    The package is importable from anywhere, as when it is installed (PYTHONPATH), and the
    driver puts it first on its own path, as a console script does.
    """
    code = f"import sys; sys.path.insert(0, {str(REPO)!r}); from runner.cli import main; sys.exit(main({argv!r}))"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )


@pytest.mark.skipif(
    not fork_server_available(), reason="the fork server is used on Linux with Python >= 3.11"
)
def test_workers_import_the_drivers_code_not_the_current_folders(tmp_path):
    """A user's folder with its own ``analysis`` package (a common name) must not shadow ours in the
    workers: the fork server gets the driver's import path, without the current folder."""
    (tmp_path / "analysis").mkdir()
    (tmp_path / "analysis" / "__init__.py").write_text("# someone else's package\n")
    (tmp_path / "sweep.toml").write_text(SWEEP)
    done = _cli(["batch", "sweep.toml", "--out", "out", "--jobs", "1", "--no-progress"], tmp_path)
    assert done.returncode == 0, done.stderr
    results = ResultsFolder(tmp_path / "out").read()
    assert len(results) == 2
    assert (results.status == "ok").all(), results.error.tolist()


def test_user_error_under_python_m_is_one_line_and_exit_2(tmp_path):
    """``python -m runner.cli``: UserError is one class also when the command line is ``__main__``."""
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "runner.cli",
            "reproduce",
            "--quick",
            "--out",
            str(tmp_path / "o"),
            "--set",
            "sensing.delay=0.2",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith("cutin-acc reproduce: error: --set sensing.delay: the sensing delay")


WATCHED_DRIVER = """\
import sys
from functools import partial
from runner.batches.driver import run_batch
from runner.batches.tasks import run_each
from sumo_scenarios.sweep import load_sweep
from tests.runner.batch_helpers import slow_run
run_batch(load_sweep(sys.argv[1]), sys.argv[2], jobs=2, start_method=sys.argv[3],
          tasks={"analytic": partial(run_each, slow_run)}, chunk_sizes={"analytic": 4})
"""

LONG_TOY = """
name = "toy"
[base]
scenario = "table1"
[axes]
sensing.delay = [0.0, 0.1, 0.2, 0.3, 0.4]
catalogue = { source = "default", n_sets = 200 }
"""


@pytest.mark.parametrize("start_method", ["spawn", "forkserver"])
def test_workers_end_when_their_driver_is_killed(tmp_path, start_method):
    """SIGKILL to the driver alone (not its process group): the workers notice within seconds
    and end, instead of waiting forever for work (1,000 runs of 20 ms would take 10 s)."""
    psutil = pytest.importorskip("psutil")
    (tmp_path / "sweep.toml").write_text(LONG_TOY)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            WATCHED_DRIVER,
            str(tmp_path / "sweep.toml"),
            str(tmp_path / "out"),
            start_method,
        ],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    driver = psutil.Process(proc.pid)
    deadline = time.monotonic() + 30
    workers = []
    while time.monotonic() < deadline and proc.poll() is None:
        workers = [p for p in driver.children(recursive=True) if "run_batch" not in " ".join(p.cmdline())]
        if len(workers) >= 3:  # two workers and the fork server or resource tracker
            break
        time.sleep(0.1)
    assert len(workers) >= 2, "the batch's workers never started"
    time.sleep(1.0)
    proc.kill()
    proc.wait(timeout=10)
    gone, alive = psutil.wait_procs(workers, timeout=10)
    for p in alive:  # do not leave anything behind, even when the test fails
        p.kill()
    assert not alive, [p.cmdline() for p in alive]
