"""Plug sweeps through the batch runner: penetration × delay × anticipation × seed, events pooled.

A :class:`PlugSweep` is what :func:`runner.batches.driver.run_batch` runs in place of a
sweep file's :class:`~sumo_scenarios.sweep.SweepSpec`: the same driver, local
pool or Dask cluster, resume and failure semantics, results folder and
manifest. Each run is one ``cutin-acc plug`` run of a SUMO configuration
(network profile, example controller; intent anticipation for φ > 0) and its
cut-in events (:func:`runner.sumo.events.analyse_run`); engine ``plug``. A run's
results row has the swept inputs (``penetration``, ``delay``,
``anticipation``, ``seed``) and, as its outcome, ``collision`` (any event
with an observed collision), ``ttc`` (the smallest observed minimum TTC of its
events, s), ``min_gap`` (the smallest observed minimum gap, m); its events
table is stored as the run's trajectory (``trajectories/plug/``, one row per
event, with the run's ``key``). :func:`pooled_events` reads them back into one
table and one validation.

A failing run (SUMO refuses the configuration, ...) is a failed row, as in any
batch; ``--resume`` runs what is missing.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

from runner.batches.tasks import _SUMO_LOCK, RunRequest, run_each
from sumo_scenarios.sweep import Axis, RunSpec

__all__ = ["PLUG_ENGINE", "DEFAULT_PLUG_SUMO_ARGS", "PlugSweep", "plug_chunk", "plug_run", "pooled_events"]

#: Engine name of plug runs in a batch.
PLUG_ENGINE = "plug"
#: SUMO options of a plug sweep's runs by default (step 0.1 s, physical-overlap collisions, warn only).
DEFAULT_PLUG_SUMO_ARGS = (
    "--step-length",
    "0.1",
    "--collision.mingap-factor",
    "0",
    "--collision.action",
    "warn",
)
_AXES = ("penetration", "delay", "anticipation")


class _PlugRun(RunSpec):
    """A plug run: the worker gets the sweep's settings and the run's axis values as its request."""

    __slots__ = ()

    def scenario_dict(self, base: dict[str, Any]) -> dict[str, Any]:
        return {**base, **self.overrides}


@dataclass(frozen=True, eq=False)
class PlugSweep:
    """Plug runs of one SUMO configuration over penetration × delay × anticipation × seed.

    Parameters
    ----------
    config : str or Path
        The SUMO configuration (``.sumocfg``).
    penetration, delay, anticipation : tuple of float
        Share of the passenger cars on the ACC, θ (s) and φ (s).
    seeds : tuple of int
    end : float, optional
        Simulated seconds (default: the configuration's end).
    sumo_args : tuple of str
        SUMO options (default :data:`DEFAULT_PLUG_SUMO_ARGS`).
    settings : dict
        :class:`runner.sumo.events.EventSettings` as a dict (default: its defaults).
    name : str
    """

    config: str
    penetration: tuple = (0.3,)
    delay: tuple = (0.3,)
    anticipation: tuple = (0.0,)
    seeds: tuple = (0,)
    end: float | None = None
    sumo_args: tuple = DEFAULT_PLUG_SUMO_ARGS
    settings: dict = field(default_factory=dict)
    name: str = "plug-sweep"

    # what the batch driver reads of a sweep
    catalogue = None
    engines = (PLUG_ENGINE,)
    keep = "trajectories"

    def __post_init__(self) -> None:
        from acc_controller.validation import ParameterError
        from runner.sumo.events import EventSettings

        object.__setattr__(self, "config", str(Path(self.config).resolve()))
        for name in (*_AXES, "seeds"):
            values = tuple(getattr(self, name))
            if not values:
                raise ParameterError(f"sweep axis {name} is empty")
            cast = int if name == "seeds" else float
            object.__setattr__(self, name, tuple(cast(v) for v in values))
        object.__setattr__(self, "settings", asdict(EventSettings(**self.settings)))
        object.__setattr__(self, "sumo_args", tuple(str(a) for a in self.sumo_args))
        if self.end is not None and not (math.isfinite(self.end) and self.end > 0):
            raise ParameterError(f"end must be a time > 0 s, got {self.end!r}")

    @property
    def axes(self) -> tuple[Axis, ...]:
        """The swept inputs (results columns ``penetration``, ``delay``, ``anticipation``)."""
        return tuple(Axis(name, getattr(self, name)) for name in _AXES)

    @property
    def base(self) -> dict[str, Any]:
        """What every run shares: configuration, end, SUMO options, event settings."""
        return {
            "config": self.config,
            "end": self.end,
            "sumo_args": list(self.sumo_args),
            "settings": self.settings,
        }

    @property
    def n_runs(self) -> int:
        """Number of runs."""
        return math.prod(len(getattr(self, name)) for name in (*_AXES, "seeds"))

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description (for the manifest)."""
        return {"name": self.name, "kind": PLUG_ENGINE, **self.base, **{n: list(getattr(self, n)) for n in _AXES},
                "seeds": list(self.seeds), "engines": list(self.engines), "keep": self.keep,
                "n_runs": self.n_runs}  # fmt: skip

    @property
    def source_text(self) -> str:
        """The sweep as JSON text (a plug sweep has no file)."""
        return json.dumps(self.describe(), sort_keys=True)

    def fingerprint(self) -> str:
        """A key of everything that decides the runs (not the name)."""
        described = {k: v for k, v in self.describe().items() if k != "name"}
        return hashlib.sha256(json.dumps(described, sort_keys=True).encode()).hexdigest()[:16]

    def input_columns(self) -> list[tuple[str, str]]:
        """The results columns of the swept inputs with their kinds."""
        return [*((name, "float") for name in _AXES), ("seed", "int")]

    def runs(self):
        """The runs, in product order (seeds last), each with a stable key."""
        fingerprint = self.fingerprint()
        for index, (p, d, a, s) in enumerate(
            product(self.penetration, self.delay, self.anticipation, self.seeds)
        ):
            inputs = {"penetration": p, "delay": d, "anticipation": a, "seed": s}
            key = hashlib.sha256(json.dumps([fingerprint, inputs], sort_keys=True).encode()).hexdigest()[:16]
            yield _PlugRun(index, key, key, PLUG_ENGINE, inputs, inputs)


def plug_run(request: RunRequest) -> dict[str, Any]:
    """One plug run and its events (one SUMO per process at a time); the events as its trajectory."""
    import numpy as np

    from runner.sumo.events import EventSettings, _sweep_run

    task = dict(request.scenario)
    task["settings"] = EventSettings(**task["settings"])
    with _SUMO_LOCK:
        _, analysis = _sweep_run(task)
    events = analysis.events
    for name in ("seed", *reversed(_AXES)):
        events.insert(0, name, task[name])
    ttc = events["observed_min_ttc"].to_numpy(float) if len(events) else np.zeros(0)
    gap = events["observed_min_gap"].to_numpy(float) if len(events) else np.zeros(0)
    return {
        "collision": bool(events["observed_collision"].any()) if len(events) else False,
        "ttc": float(ttc.min()) if ttc.size else None,
        "min_gap": float(gap.min()) if gap.size else None,
        "t_min_gap": None,
        "trajectory": events,
    }


def plug_chunk(requests: list[RunRequest]) -> list[dict]:
    """Plug runs, one after the other in this worker process."""
    return run_each(plug_run, requests)


def pooled_events(out_dir: str | Path):
    """The events of every finished run of a plug batch in ``out_dir``, pooled into one validation.

    Returns
    -------
    runner.sumo.events.EventAnalysis
        ``events`` (with the run's ``key`` and inputs), no windows, ``validation``
        (:func:`analysis.traffic.event_scores.validation_summary` of all events, and ``runs``:
        the finished runs' inputs).
    """
    from analysis.traffic.event_scores import validation_summary
    from runner.batches.store import ResultsFolder
    from runner.sumo.events import EventAnalysis

    folder = ResultsFolder(out_dir)
    results = folder.read().sort_values("run_index")
    ok = results[results["status"] == "ok"]
    try:
        events = folder.read_trajectories(PLUG_ENGINE)
    except FileNotFoundError:
        events = None
    if events is None or len(events) == 0:
        import pandas as pd

        events = pd.DataFrame()
        validation = {"counts": {"events": 0}}
    else:
        validation = validation_summary(events.reset_index(drop=True))
    validation["runs"] = [
        f"p={r.penetration:g} θ={r.delay:g} φ={r.anticipation:g} seed={r.seed}" for r in ok.itertuples()
    ]
    validation["failed_runs"] = int((results["status"] == "failed").sum())
    return EventAnalysis(events.reset_index(drop=True), None, validation)


#: Keys of a plug sweep file's ``[plug]`` table, of its ``[plug.axes]`` and ``[plug.events]``.
PLUG_KEYS = ("config", "end", "sumo_args", "axes", "events")
PLUG_AXES_KEYS = ("penetration", "delay", "anticipation", "seeds")


def load_plug_sweep(path: str | Path) -> PlugSweep | None:
    """A plug sweep file (a TOML file with a ``[plug]`` table), or ``None`` for another sweep file.

    ::

        name = "ramp"
        [plug]
        config = "ramp.sumocfg"            # relative to this file's folder first
        end = 600                           # simulated seconds (default: the configuration's)
        sumo_args = ["--step-length", "0.1"]
        [plug.axes]
        penetration = [0.1, 0.3]
        delay = [0.3]
        anticipation = [0.0]
        seeds = [1, 2]
        [plug.events]                       # runner.sumo.events.EventSettings
        n_sets = 20

    Raises
    ------
    acc_controller.validation.ParameterError
        One line naming the file and the key.
    """
    try:  # Python >= 3.11
        import tomllib
    except ModuleNotFoundError:  # pragma: no cover - Python 3.10
        import tomli as tomllib

    from acc_controller.validation import ParameterError
    from runner.sumo.events import EventSettings

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError):
        return None  # not ours: the sweep-file loader reports it
    if "plug" not in data:
        return None
    plug = data["plug"]
    where = f"{path}: plug"
    if not isinstance(plug, dict) or (unknown := sorted(set(plug) - set(PLUG_KEYS))):
        raise ParameterError(f"{where}: unknown keys {unknown}; expected {', '.join(PLUG_KEYS)}")
    if "config" not in plug:
        raise ParameterError(f"{where}.config is missing (the SUMO configuration)")
    config = Path(plug["config"])
    if not config.is_absolute() and (path.parent / config).exists():
        config = path.parent / config
    if not config.is_file():
        raise ParameterError(f"{where}.config: no file {plug['config']!r}")
    axes = plug.get("axes", {})
    if not isinstance(axes, dict) or (unknown := sorted(set(axes) - set(PLUG_AXES_KEYS))):
        raise ParameterError(f"{where}.axes: unknown keys {unknown}; expected {', '.join(PLUG_AXES_KEYS)}")
    for key, values in axes.items():
        if not (isinstance(values, list) and all(isinstance(v, (int, float)) for v in values)):
            raise ParameterError(f"{where}.axes.{key} must be a list of numbers, got {values!r}")
    events = plug.get("events", {})
    try:
        EventSettings(**events)
    except TypeError as exc:
        raise ParameterError(f"{where}.events: {exc}") from None
    sumo_args = plug.get("sumo_args", list(DEFAULT_PLUG_SUMO_ARGS))
    if not (isinstance(sumo_args, list) and all(isinstance(a, str) for a in sumo_args)):
        raise ParameterError(f"{where}.sumo_args must be a list of strings, got {sumo_args!r}")
    end = plug.get("end")
    if end is not None and not isinstance(end, (int, float)):
        raise ParameterError(f"{where}.end must be a number of seconds, got {end!r}")
    return PlugSweep(
        config,
        **{k: tuple(v) for k, v in axes.items()},
        end=None if end is None else float(end),
        sumo_args=tuple(sumo_args),
        settings=events,
        name=str(data.get("name", path.stem)),
    )
