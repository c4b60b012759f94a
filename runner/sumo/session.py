"""A SUMO simulation session: libsumo in this process, or traci to a SUMO (GUI) subprocess.

libsumo runs SUMO inside the Python process and holds **one** simulation per
process; a second ``libsumo.start()`` raises nothing and silently discards
the running one (docs/design.md §6.1). :class:`Session` guards against that: while
a libsumo session is open (or libsumo was started by other code), starting
another raises :class:`SessionError`. A session may be used from any one
thread at a time (libsumo works from a non-main thread when only one thread
uses it). With ``backend="traci"`` SUMO (or ``sumo-gui``) runs as a
subprocess and several sessions may coexist.

Both backends expose the same API (``session.conn.vehicle.getSpeed(...)``,
``session.conn.simulationStep()``), so code written against
``session.conn`` runs with either.

Importing libsumo prints a warning to stdout when the installed pyarrow
differs from the libarrow SUMO was built against (libsumo 1.28: libarrow 23).
This module imports libsumo with that print captured and logged instead, so
``--json`` output stays clean. Whether the combination works was checked:
the test suite runs SUMO with Parquet FCD output, reads it with pyarrow and
writes Parquet in the same process.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import sys
import tempfile
import threading
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType
from typing import Any

from sumo_scenarios.network import sumo_binary

__all__ = [
    "fast_call",
    "raw_libsumo",
    "Session",
    "SessionError",
    "SumoError",
    "import_libsumo",
    "libsumo_busy",
    "require_display",
    "sumo_exceptions",
]

logger = logging.getLogger(__name__)


def raw_libsumo(conn: Any) -> Any:
    """libsumo's SWIG module when ``conn`` is libsumo, else None (traci, a traci connection)."""
    if getattr(conn, "isLibsumo", lambda: False)():
        try:
            from libsumo import _libsumo

            return _libsumo
        except ImportError:  # pragma: no cover - other libsumo layouts
            pass
    return None


def fast_call(conn: Any, domain: str, name: str) -> Any:
    """``conn.<domain>.<name>``, as libsumo's SWIG function ``<domain>_<name>`` under libsumo.

    The one place that decides the libsumo fast path: the SWIG function is the
    same call without the Python wrapper's argument handling (about a
    microsecond per call, which counts per vehicle and step). Its results are
    the same, except that ``vehicle_getLeader`` returns ``("", -1.0)`` where
    the wrapper returns ``None``.

    Examples
    --------
    >>> from runner.sumo.session import fast_call
    >>> import traci
    >>> fast_call(traci, "vehicle", "getSpeed") == traci.vehicle.getSpeed
    True
    """
    raw = raw_libsumo(conn)
    if raw is not None:
        return getattr(raw, f"{domain}_{name}")
    return getattr(getattr(conn, domain), name)


class SessionError(RuntimeError):
    """A session cannot be opened or used (e.g. libsumo already runs a simulation)."""


class SumoError(RuntimeError):
    """SUMO refused its inputs or failed while running; the message carries SUMO's own words."""


_LOCK = threading.Lock()
_ACTIVE: Session | None = None
_LIBSUMO: ModuleType | None = None


def import_libsumo() -> ModuleType:
    """Import libsumo once, logging (not printing) its pyarrow version warning."""
    global _LIBSUMO
    if _LIBSUMO is None:
        buffer = io.StringIO()
        with contextlib.redirect_stdout(buffer):
            import libsumo
        message = " ".join(buffer.getvalue().split())
        if message:
            logger.info("libsumo import: %s", message)
        _LIBSUMO = libsumo
    return _LIBSUMO


def sumo_exceptions() -> tuple[type[BaseException], ...]:
    """The exception classes libsumo and traci raise for SUMO-side errors."""
    import traci

    libsumo = import_libsumo()
    return (
        libsumo.TraCIException,
        libsumo.libsumo.FatalTraCIError,
        traci.exceptions.TraCIException,
        traci.exceptions.FatalTraCIError,
    )


def require_display() -> None:
    """Refuse to start ``sumo-gui`` on Linux without a display.

    Without ``DISPLAY`` or ``WAYLAND_DISPLAY`` sumo-gui exits at once and
    traci retries its connection forever ("Retrying in 1 seconds").

    Raises
    ------
    SessionError
        On Linux with neither variable set.
    """
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise SessionError(
            "sumo-gui needs a display, and neither DISPLAY nor WAYLAND_DISPLAY is set: "
            "run without --gui, or under xvfb-run"
        )


def libsumo_busy() -> bool:
    """Whether a libsumo simulation is running in this process (ours or anyone's)."""
    if _ACTIVE is not None and _ACTIVE.backend == "libsumo":
        return True
    return bool(import_libsumo().simulation.isLoaded())


# Anonymous file reused by every libsumo start of this process (under _LOCK), and
# the process that opened it: a forked child opens its own (a shared file
# description would mix the captures of parent and child).
_STARTUP_SINK: Any = None
_STARTUP_PID = 0


@contextlib.contextmanager
def _stderr_captured():
    """Send the process's file descriptor 2 (where SUMO prints start-up errors) to a scratch file.

    Yields a function returning what was written there, one line. The file is
    anonymous (no name on disk), created once per process and emptied on each
    use; callers hold ``_LOCK``, so no two starts use it at once.
    """
    global _STARTUP_SINK, _STARTUP_PID
    if _STARTUP_SINK is None or _STARTUP_PID != os.getpid():
        _STARTUP_SINK = tempfile.TemporaryFile(prefix="cutin-acc-sumo-startup-")
        _STARTUP_PID = os.getpid()
    fd = _STARTUP_SINK.fileno()
    os.lseek(fd, 0, os.SEEK_SET)
    os.ftruncate(fd, 0)

    def captured() -> str:
        os.lseek(fd, 0, os.SEEK_SET)
        chunks = []
        while chunk := os.read(fd, 65536):
            chunks.append(chunk)
        return _one_line(b"".join(chunks).decode(errors="replace"))

    sys.stderr.flush()
    saved = os.dup(2)
    try:
        os.dup2(fd, 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
    finally:
        os.close(saved)


def _one_line(text: str) -> str:
    return " | ".join(line.strip() for line in text.splitlines() if line.strip())


def _read(path: Path | None) -> str:
    if path is None or not path.exists():
        return ""
    return _one_line(path.read_text(errors="replace"))


class Session:
    """One running SUMO simulation.

    Parameters
    ----------
    args : list of str
        SUMO arguments without the binary, e.g. ``["-c", "run.sumocfg"]``.
    backend : {"libsumo", "traci"}
        ``libsumo`` (fast, in-process, one per process) or ``traci`` (a
        subprocess over a socket; needed for ``gui=True``).
    gui : bool
        Run ``sumo-gui`` (traci only).
    error_log : path, optional
        SUMO's ``--error-log``; a temporary file by default. Its text is put
        into the exception when SUMO fails to start.

    Raises
    ------
    SessionError
        If a libsumo simulation is already running in this process, or on a
        bad backend.
    SumoError
        If SUMO refuses the arguments or inputs (SUMO's message included).

    Examples
    --------
    >>> from runner.sumo.session import Session
    >>> with Session(["-n", "my.net.xml", "-r", "my.rou.xml"]) as session:  # doctest: +SKIP
    ...     session.conn.simulationStep()
    """

    def __init__(
        self,
        args: list[str],
        *,
        backend: str = "libsumo",
        gui: bool = False,
        error_log: Path | str | None = None,
    ) -> None:
        if backend not in ("libsumo", "traci"):
            raise SessionError(f"backend must be 'libsumo' or 'traci', got {backend!r}")
        if gui and backend != "traci":
            raise SessionError("gui=True needs backend='traci' (libsumo has no GUI)")
        if gui:
            require_display()
        self.backend = backend
        self.args = [str(a) for a in args]
        self._tmp: tempfile.TemporaryDirectory | None = None
        if error_log is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="cutin-acc-sumo-")
            error_log = Path(self._tmp.name) / "errors.log"
        self.error_log = Path(error_log)
        self.conn: Any = None
        self._label: str | None = None
        self._closed = False
        self._origin = ""
        if backend == "libsumo":
            self._start_libsumo()
        else:
            self._start_traci(gui)

    # ---------------------------------------------------------------- start
    def _command(self, binary: str) -> list[str]:
        return [str(sumo_binary(binary)), *self.args, "--error-log", str(self.error_log)]

    def _start_libsumo(self) -> None:
        global _ACTIVE
        libsumo = import_libsumo()
        with _LOCK:
            if _ACTIVE is not None:
                raise SessionError(
                    "a libsumo simulation is already running in this process "
                    f"(started {_ACTIVE._origin}); libsumo holds one simulation per process and a "
                    "second start would silently discard the first: close it first, or use "
                    "backend='traci'"
                )
            if libsumo.simulation.isLoaded():
                raise SessionError(
                    "libsumo already runs a simulation started outside cutin-acc in this process; "
                    "call libsumo.close() first, or use backend='traci'"
                )
            # Three frames up from here (past __init__ and the code calling Session):
            # a frame walk, not a stack extraction, which would read source lines.
            caller = sys._getframe()
            for _ in range(3):
                caller = caller.f_back or caller
            self._origin = (
                f"in thread {threading.current_thread().name!r} at "
                f"{os.path.basename(caller.f_code.co_filename)}:{caller.f_lineno}"
            )
            try:
                # SUMO prints errors found before its error log is open (a missing
                # file, a bad option) to stderr only: capture them for the message.
                with _stderr_captured() as startup:
                    libsumo.start(self._command("sumo"))
            except sumo_exceptions() as exc:
                detail = _read(self.error_log) or startup() or str(exc)
                self._cleanup()
                raise SumoError(f"SUMO did not start: {detail}") from None
            self.conn = libsumo
            _ACTIVE = self

    def _start_traci(self, gui: bool) -> None:
        import traci

        self._label = f"cutin-acc-{id(self)}"
        try:
            traci.start(self._command("sumo-gui" if gui else "sumo"), label=self._label)
        except (traci.TraCIException, traci.FatalTraCIError) as exc:
            detail = _read(self.error_log) or str(exc)
            self._cleanup()
            raise SumoError(f"SUMO did not start: {detail}") from None
        self.conn = traci.getConnection(self._label)

    # ---------------------------------------------------------------- use
    @property
    def is_libsumo(self) -> bool:
        """True for the in-process backend."""
        return self.backend == "libsumo"

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def error_text(self) -> str:
        """SUMO's error log so far, one line."""
        return _read(self.error_log)

    def version(self) -> str:
        """SUMO's version string, e.g. ``"SUMO 1.28.0"``."""
        return str(self.conn.getVersion()[1])

    def failure(self, exc: BaseException, during: str) -> SumoError:
        """The :class:`SumoError` for an exception SUMO raised during ``during``, with its error log."""
        detail = self.error_text()
        return SumoError(f"SUMO failed during {during}: {exc}" + (f" ({detail})" if detail else ""))

    def insert(self, vehicle_ids: Iterable[str]) -> None:
        """Step once (SUMO inserts the vehicles departing at the start) and require ``vehicle_ids``."""
        self._check_open()
        self.conn.simulationStep()
        present = set(self.conn.vehicle.getIDList())
        missing = [v for v in vehicle_ids if v not in present]
        if missing:
            detail = self.error_text()
            raise SumoError(
                f"SUMO did not insert {', '.join(missing[:5])} at the start"
                + (f": {detail}" if detail else "")
            )

    def load(self, args: list[str]) -> None:
        """Restart the simulation in place with new arguments (libsumo ``load``; traci ``load``)."""
        self._check_open()
        self.args = [str(a) for a in args]
        try:
            self.conn.load([*self.args, "--error-log", str(self.error_log)])
        except Exception as exc:  # TraCIException of either backend
            detail = self.error_text() or str(exc)
            raise SumoError(f"SUMO did not load: {detail}") from None

    def _check_open(self) -> None:
        if self._closed:
            raise SessionError("the session is closed")

    def close(self) -> None:
        """End the simulation (idempotent)."""
        global _ACTIVE
        if self._closed:
            return
        self._closed = True
        try:
            if self.conn is not None:
                self.conn.close()
        except Exception as exc:  # closing a crashed simulation
            logger.debug("closing SUMO: %s", exc)
        finally:
            if self.backend == "libsumo":
                with _LOCK:
                    if _ACTIVE is self:
                        _ACTIVE = None
            self._cleanup()

    def _cleanup(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - safety net
        if not getattr(self, "_closed", True):
            self.close()
