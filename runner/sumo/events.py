"""Cut-in events of a plug run and their validation: read a results folder, analyse, write.

:func:`analyse_run` takes a run's states, collisions and settings (a
:class:`~runner.sumo.plug.PlugResult` with the settings of ``summary.json``, or the
folder's files) and returns an :class:`EventAnalysis`: the events table
(:func:`analysis.traffic.events.extract_events`) joined with the replay
(:func:`analysis.traffic.event_replay.replay_events`) and the study's SSM
(:func:`analysis.traffic.event_predictions.predict_events`), and the validation
(:func:`analysis.traffic.event_scores.validation_summary`). :func:`analyse_folder`
reads a ``cutin-acc plug`` results folder, :func:`write_analysis` writes
``events.parquet``, ``validation.json`` and the figures.

The follower's parameters are the run's: the one controller of
``summary.json``, or, with a catalogue, the set the plugin gave each vehicle
(the same seeded draw, :meth:`runner.sumo.fleet.FleetSelection.set_index`).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from acc_controller.catalogue import CATALOGUE_COLUMNS, ParameterCatalogue
from acc_controller.parameters import ControllerParams, ResponseParams, SensingParams
from acc_controller.validation import ParameterError
from analysis.traffic.event_predictions import predict_events, prediction_scenario
from analysis.traffic.event_replay import replay_events
from analysis.traffic.event_scores import validation_summary
from analysis.traffic.events import EventWindows, extract_events, sumo_ssm_columns
from runner.sumo.fleet import FleetSelection

__all__ = [
    "NeighbourRecorder",
    "NEIGHBOUR_COLUMNS",
    "EventAnalysis",
    "EventSettings",
    "follower_parameters",
    "analyse_run",
    "analyse_folder",
    "write_analysis",
    "read_ssm",
    "pool_analyses",
    "sweep_events",
    "ASSUMPTIONS",
]

#: The study's assumed manoeuvre of prediction (b): ``dip`` (the cut-in vehicle's velocity dip, the
#: follower's response as in the run) or ``max-braking`` (the dip, and the follower at u_b from its switch).
ASSUMPTIONS = ("dip", "max-braking")


@dataclass(frozen=True)
class EventSettings:
    """How events are cut out and predicted.

    Attributes
    ----------
    before : float
        ``t0 - t^l`` (s), the study's 1 s.
    horizon : float
        Window after the cut-in (s), the study's 5 s.
    assume : str
        One of :data:`ASSUMPTIONS`.
    max_braking : float or None
        u_b (m/s²) for ``assume="max-braking"``; default the run's response's.
    n_sets : int
        Catalogue sets of the stochastic SSM: a seeded sample of this many of
        ``catalogue`` (0: all).
    sample_seed : int
        Seed of that sample.
    """

    before: float = 1.0
    horizon: float = 5.0
    assume: str = "dip"
    max_braking: float | None = None
    n_sets: int = 20
    sample_seed: int = 0

    def __post_init__(self) -> None:
        if self.assume not in ASSUMPTIONS:
            raise ParameterError(f"assume must be one of {', '.join(ASSUMPTIONS)}, got {self.assume!r}")
        if not (isinstance(self.n_sets, int) and self.n_sets >= 0):
            raise ParameterError(f"n_sets must be an integer >= 0, got {self.n_sets!r}")
        if self.max_braking is not None and not (math.isfinite(self.max_braking) and self.max_braking < 0):
            raise ParameterError(f"max_braking must be < 0 m/s², got {self.max_braking!r}")


@dataclass
class EventAnalysis:
    """Events of one run (or pooled runs) with both predictions and their validation.

    Attributes
    ----------
    events : pandas.DataFrame
        One row per event: :data:`analysis.traffic.events.EVENT_COLUMNS`, ``flag_*``,
        ``clean``, :data:`analysis.traffic.event_replay.REPLAY_COLUMNS`,
        :data:`analysis.traffic.event_predictions.PREDICTION_COLUMNS`.
    windows : EventWindows or None
        The recorded windows (None without events).
    validation : dict
        :func:`analysis.traffic.event_scores.validation_summary`, with ``settings`` and ``notes``.
    """

    events: pd.DataFrame
    windows: EventWindows | None
    validation: dict = field(default_factory=dict)


def follower_parameters(summary: dict, vehicles, config_dir: Path | None = None) -> pd.DataFrame:
    """Each controlled vehicle's controller (columns of the catalogue), from a plug run's settings.

    Parameters
    ----------
    summary : dict
        ``summary.json`` of ``cutin-acc plug`` (``controller``: the parameters, or
        ``"catalogue PATH"``; ``seed``).
    vehicles : iterable of str
        The vehicle ids.

    Examples
    --------
    >>> from runner.sumo.events import follower_parameters
    >>> p = follower_parameters({"controller": {"ks": 0.26, "kv": 0.71, "ka": -1.31, "time_gap": 1.18,
    ...                          "standstill": 7.64, "lag": 0.37}, "seed": 0}, ["a", "b"])
    >>> float(p.loc["b", "time_gap"]), list(p.index)
    (1.18, ['a', 'b'])
    """
    from sumo_scenarios.files import load_catalogue

    vehicles = [str(v) for v in vehicles]
    controller = summary.get("controller")
    if isinstance(controller, dict):
        params = ControllerParams(**{c: float(controller[c]) for c in CATALOGUE_COLUMNS})
        return pd.DataFrame(
            {c: np.full(len(vehicles), getattr(params, c)) for c in CATALOGUE_COLUMNS}, index=vehicles
        )
    if isinstance(controller, str) and controller.startswith("catalogue "):
        source = controller[len("catalogue ") :]
        path = None if source in ("default", "None") else Path(source)
        if path is not None and not path.is_absolute() and config_dir is not None and not path.exists():
            path = config_dir / path
        catalogue = load_catalogue(path)
        fleet = FleetSelection(seed=int(summary.get("seed", 0)))
        index = np.array([fleet.set_index(v, len(catalogue)) for v in vehicles], dtype=np.int64)
        sets = catalogue.subset(index) if len(vehicles) else catalogue.subset(np.zeros(0, dtype=np.int64))
        return pd.DataFrame({c: getattr(sets, c) for c in CATALOGUE_COLUMNS}, index=vehicles)
    raise ParameterError(
        f"summary.json's controller must be the parameters or 'catalogue PATH', got {controller!r}"
    )


#: Columns of :meth:`NeighbourRecorder.table`.
NEIGHBOUR_COLUMNS = ("time", "vehicle", "other", "side", "spacing_m", "speed_mps")
#: getNeighbors modes: bit 0 right (1) / left (0), bit 1 leaders (as runner.sumo.plugin's).
_NEIGHBOUR_MODES = ((+1, 0b010), (-1, 0b011))


class NeighbourRecorder:
    """Per step, the adjacent-lane leaders of the controlled vehicles: a cut-in vehicle before it is sensed.

    The plug run's states hold only what each controlled vehicle's sensor reported,
    so a cut-in vehicle's state at ``t^l`` (1 s before it is sensed) is carried back
    from the cut-in (:mod:`analysis.traffic.events`). A plug loop that calls
    :meth:`record` after each ``plugin.step()`` keeps it instead: for every
    controlled vehicle, SUMO's ``getNeighbors`` left and right leaders with the
    spacing the sensor would report (the gap plus the follower's minGap plus
    ``reference_length``, or the neighbour's own length for the study's law:
    the conversion of :class:`runner.sumo.plugin.AccPlugin`) and their speed. Cost: two
    ``getNeighbors`` calls per controlled vehicle and step, one ``getSpeed`` per
    neighbour. :func:`analysis.traffic.events.extract_events` takes the table as ``neighbours``.

    Parameters
    ----------
    reference_length : float or None
        The network profile's ``reference_length`` (m); ``None``: the neighbour's length.
    """

    def __init__(self, reference_length: float | None = None) -> None:
        self.reference_length = reference_length
        self._rows: list[tuple] = []
        self._min_gap: dict[str, float] = {}
        self._length: dict[str, float] = {}

    def record(self, vehicle_domain, vehicle_ids, state_time: float) -> None:
        """Record the neighbours of ``vehicle_ids`` (libsumo/traci ``vehicle`` domain) at ``state_time`` (s)."""
        get = vehicle_domain.getNeighbors
        for v in vehicle_ids:
            if v not in self._min_gap:
                self._min_gap[v] = vehicle_domain.getMinGap(v)
            for side, mode in _NEIGHBOUR_MODES:
                for other, dist in get(v, mode):
                    if self.reference_length is None:
                        if other not in self._length:
                            self._length[other] = vehicle_domain.getLength(other)
                        length = self._length[other]
                    else:
                        length = self.reference_length
                    self._rows.append(
                        (
                            state_time,
                            v,
                            other,
                            side,
                            dist + self._min_gap[v] + length,
                            vehicle_domain.getSpeed(other),
                        )
                    )

    def table(self) -> pd.DataFrame:
        """Everything recorded, columns :data:`NEIGHBOUR_COLUMNS`."""
        return pd.DataFrame(self._rows, columns=list(NEIGHBOUR_COLUMNS))


def read_ssm(path: str | Path) -> pd.DataFrame:
    """SUMO's SSM-device output (``--device.ssm.file``) as rows ``ego, foe, begin, end, measure, value, time``.

    One row per logged extreme (``minTTC``, ``maxDRAC``, ...) of each conflict; ``NA`` values are NaN.
    """
    import xml.etree.ElementTree as ET

    rows = []
    for _, element in ET.iterparse(str(path), events=("end",)):
        if element.tag != "conflict":
            continue
        base = (
            element.get("ego"),
            element.get("foe"),
            float(element.get("begin")),
            float(element.get("end")),
        )
        for child in element:
            value, t = child.get("value"), child.get("time")
            rows.append(
                (*base, child.tag, float(value) if value not in (None, "NA") else math.nan,
                 float(t) if t not in (None, "NA") else math.nan)
            )  # fmt: skip
        element.clear()
    return pd.DataFrame(rows, columns=["ego", "foe", "begin", "end", "measure", "value", "time"])


def _sample(catalogue: ParameterCatalogue, n_sets: int, seed: int) -> ParameterCatalogue:
    if n_sets == 0 or n_sets >= len(catalogue):
        return catalogue
    rng = np.random.default_rng(seed)
    return catalogue.subset(np.sort(rng.choice(len(catalogue), size=n_sets, replace=False)))


def analyse_run(
    states: pd.DataFrame,
    collisions: pd.DataFrame,
    summary: dict,
    *,
    settings: EventSettings | None = None,
    catalogue: ParameterCatalogue | None = None,
    params: pd.DataFrame | None = None,
    neighbours: pd.DataFrame | None = None,
    ssm: pd.DataFrame | None = None,
) -> EventAnalysis:
    """Events, replay, predictions and validation of one plug run.

    Parameters
    ----------
    states, collisions : pandas.DataFrame
        :attr:`runner.sumo.plug.PlugResult.states` and ``.collisions`` (or the folder's files).
    summary : dict
        The run's settings as in ``summary.json`` (``sensing``, ``response``,
        ``network_profile``, ``controller``, ``seed``, ``end_time``).
    settings : EventSettings, optional
    catalogue : ParameterCatalogue, optional
        The catalogue of the stochastic SSM (default the shipped one), sampled per ``settings.n_sets``.
    params : pandas.DataFrame, optional
        The followers' parameters (default :func:`follower_parameters` of ``summary``).
    neighbours : pandas.DataFrame, optional
        :meth:`NeighbourRecorder.table` of the run, if it was recorded.
    ssm : pandas.DataFrame, optional
        :func:`read_ssm` of the run's SUMO SSM-device output: adds its TTC and DRAC per
        event (:func:`analysis.traffic.events.sumo_ssm_columns`) and their scores.
    """
    from sumo_scenarios.files import load_catalogue

    settings = EventSettings() if settings is None else settings
    sensing = SensingParams(**{k: v for k, v in summary["sensing"].items() if k != "prediction_accuracy"})
    response = ResponseParams(**summary["response"])
    profile = summary.get("network_profile")
    length = float(profile["reference_length"]) if profile else 3.0
    bounds = (float(profile["min_accel"]), float(profile["max_accel"])) if profile else (-math.inf, math.inf)
    # the profile's collision avoidance, modelled by the replay (its stopping spacing stop_gap + l')
    avoidance = float(profile["stop_gap"]) + length if profile and "stop_gap" in profile else None
    if params is None:
        params = follower_parameters(summary, pd.unique(states["vehicle"]) if len(states) else [])
    events, windows = extract_events(
        states,
        params,
        collisions,
        length=length,
        before=settings.before,
        horizon=settings.horizon,
        end_time=summary.get("end_time"),
        windows=True,
        neighbours=neighbours,
    )
    notes = []
    if response.mode == "max-braking":
        replay_braking = response.max_braking
    else:
        replay_braking = None
    try:
        replayed = replay_events(
            events,
            windows,
            delay=sensing.delay,
            demand_bounds=bounds,
            max_braking=replay_braking,
            length=length,
            avoidance_spacing=avoidance,
        )
    except ParameterError as exc:  # θ = 0 or off the grid: the replay needs a whole number of steps
        notes.append(f"no replay: {exc}")
        replayed = replay_events(events.iloc[:0], None, delay=sensing.delay)
        replayed = replayed.reindex(events.index)
        replayed["replayed"] = False
        replayed["replay_collision"] = False
    if settings.assume == "max-braking":
        u_b = response.max_braking if settings.max_braking is None else settings.max_braking
        assumed = ResponseParams(mode="max-braking", max_braking=u_b)
    else:
        assumed = response
    scenario = prediction_scenario(
        sensing, assumed, before=settings.before, horizon=settings.horizon, length=length
    )
    sample = _sample(
        load_catalogue() if catalogue is None else catalogue, settings.n_sets, settings.sample_seed
    )
    predicted = predict_events(events, scenario, sample)
    table = events.join(replayed).join(predicted)
    if ssm is not None:
        table = table.join(sumo_ssm_columns(events, ssm, settings.horizon))
    if profile:
        notes.append(
            "network profile: the replay models the demand bounds, the set speed"
            + (" and the collision avoidance" if avoidance is not None else ", not the collision avoidance")
            + ", not the jerk limit nor SUMO's safe speed in hand-over zones; replay.modelled holds the "
            "events whose only flags are laws the replay models"
        )
    else:
        notes.append(
            "study profile: gap = spacing - l' is the bumper gap only behind vehicles of length l' "
            "(the law's spacing includes the sensed vehicle's own length)"
        )
    validation = validation_summary(table)
    validation["settings"] = {
        "before_s": settings.before,
        "horizon_s": settings.horizon,
        "assume": settings.assume,
        "response": {"mode": assumed.mode, "max_braking": assumed.max_braking},
        "delay_s": sensing.delay,
        "anticipation_s": sensing.anticipation,
        "length_m": length,
        "demand_bounds": [b if math.isfinite(b) else None for b in bounds],
        "catalogue_sets": len(sample),
        "sample_seed": settings.sample_seed,
    }
    validation["notes"] = notes
    return EventAnalysis(table, windows, validation)


def analyse_folder(
    folder: str | Path, *, settings: EventSettings | None = None, catalogue: ParameterCatalogue | None = None
) -> EventAnalysis:
    """:func:`analyse_run` on a ``cutin-acc plug`` results folder.

    Also read when there: ``neighbours.parquet`` (:class:`NeighbourRecorder`) and SUMO's
    SSM-device output (``ssm.xml`` in the folder, or the ``--device.ssm.file`` of the
    run's SUMO options, e.g. ``cutin-acc plug ... -- --device.ssm.probability 1
    --device.ssm.measures "TTC DRAC" --device.ssm.file DIR/ssm.xml``).

    Raises
    ------
    FileNotFoundError
        No ``states.parquet`` or ``summary.json`` in ``folder``.
    """
    folder = Path(folder)
    for name in ("states.parquet", "summary.json"):
        if not (folder / name).is_file():
            raise FileNotFoundError(f"{folder} is not a plug results folder: no {name}")
    states = pd.read_parquet(folder / "states.parquet")
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    path = folder / "collisions.csv"
    collisions = pd.read_csv(path) if path.is_file() and path.stat().st_size else None
    config = summary.get("config")
    path = folder / "neighbours.parquet"
    neighbours = pd.read_parquet(path) if path.is_file() else None
    ssm_path = _ssm_file(folder, summary)
    ssm = read_ssm(ssm_path) if ssm_path is not None else None
    return analyse_run(
        states,
        collisions,
        summary,
        settings=settings,
        catalogue=catalogue,
        params=follower_parameters(
            summary,
            pd.unique(states["vehicle"]) if len(states) else [],
            Path(config).parent if config else None,
        ),
        neighbours=neighbours,
        ssm=ssm,
    )


def _ssm_file(folder: Path, summary: dict) -> Path | None:
    """The run's SSM-device output: ``ssm.xml`` in the folder, or the ``--device.ssm.file`` given to SUMO."""
    if (folder / "ssm.xml").is_file():
        return folder / "ssm.xml"
    args = list(summary.get("sumo_args") or [])
    if "--device.ssm.file" in args[:-1]:
        path = Path(args[args.index("--device.ssm.file") + 1])
        for candidate in (path, folder / path):
            if candidate.is_file():
                return candidate
    return None


def write_analysis(result: EventAnalysis, out: str | Path, dpi: int = 120) -> list[Path]:
    """Write ``events.parquet``, ``validation.json`` and the figures into ``out``; returns the files."""
    import matplotlib.pyplot as plt

    from analysis.figures import events as fe
    from runner.commands.common import json_ready

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "events.parquet", out / "validation.json"]
    result.events.to_parquet(files[0], index=False)
    files[1].write_text(json.dumps(json_ready(result.validation), indent=2) + "\n", encoding="utf-8")
    ev = result.events
    figures = {
        "events_min_gap.png": lambda: fe.min_gap_figure(ev),
        "events_roc.png": lambda: fe.roc_figure(ev),
        "events_inverse_ttc.png": lambda: fe.inverse_ttc_figure(ev),
        "events_distributions.png": lambda: fe.distributions_figure(ev),
    }
    if len(ev) and result.windows is not None:
        # the worst event: the smallest observed minimum TTC, then the smallest minimum gap
        gap = np.where(np.isfinite(ev.observed_min_gap), ev.observed_min_gap, np.inf)
        worst = int(np.lexsort((gap, np.nan_to_num(ev.observed_min_ttc.to_numpy(float), nan=np.inf)))[0])
        figures["events_worst_time_space.png"] = lambda: fe.time_space_figure(ev, result.windows, worst)
    for name, make in figures.items():
        fig = make()
        fig.savefig(out / name, dpi=dpi)
        plt.close(fig)
        files.append(out / name)
    return files


def pool_analyses(analyses: list[EventAnalysis], names: list[str]) -> EventAnalysis:
    """Several runs' analyses as one: events stacked (with their ``run``), one validation."""
    tables = []
    for name, a in zip(names, analyses):
        t = a.events.copy()
        t.insert(0, "run", name)
        tables.append(t)
    events = pd.concat(tables, ignore_index=True)
    events["event"] = np.arange(len(events))
    wins = [a.windows for a in analyses if a.windows is not None]
    windows = None
    if wins and all(w.present.shape[1] == wins[0].present.shape[1] and w.step == wins[0].step for w in wins):
        windows = EventWindows(
            step=wins[0].step,
            start_column=wins[0].start_column,
            **{
                f: np.concatenate([getattr(w, f) for w in wins])
                for f in EventWindows.__dataclass_fields__
                if f not in ("step", "start_column")
            },
        )
        if windows.present.shape[0] != len(events):
            windows = None
    validation = validation_summary(events)
    validation["runs"] = names
    validation["settings"] = analyses[0].validation.get("settings", {})
    validation["notes"] = sorted({n for a in analyses for n in a.validation.get("notes", [])})
    return EventAnalysis(events, windows, validation)


def _sweep_run(task: dict) -> tuple[dict, EventAnalysis]:
    """One plug run of a sweep and its events (in a worker process: one SUMO per process)."""
    from acc_controller.network_profile import NetworkProfile
    from acc_controller.parameters import EXAMPLE_CONTROLLER
    from runner.sumo.plug import run_plugged

    profile = NetworkProfile()
    sensing = SensingParams(delay=task["delay"], anticipation=task["anticipation"])
    response = ResponseParams()
    intent = None
    if task["anticipation"] > 0:
        from acc_controller.anticipation import IntentPredictor

        intent = IntentPredictor(task["anticipation"])
    result = run_plugged(
        task["config"], vclasses=("passenger",), penetration=task["penetration"], seed=task["seed"],
        profile=profile, params=EXAMPLE_CONTROLLER, sensing=sensing, response=response, end=task["end"],
        sumo_args=task["sumo_args"], intent=intent, record_neighbours=True,
    )  # fmt: skip
    summary = {
        "controller": {c: getattr(EXAMPLE_CONTROLLER, c) for c in CATALOGUE_COLUMNS},
        "sensing": {"delay": sensing.delay, "anticipation": sensing.anticipation},
        "response": {"mode": response.mode, "max_braking": response.max_braking},
        "network_profile": {
            "reference_length": profile.reference_length,
            "min_accel": profile.min_accel,
            "max_accel": profile.max_accel,
            "stop_gap": profile.stop_gap,
            "jerk_limit": profile.jerk_limit,
        },
        "seed": task["seed"],
        "end_time": result.end_time - session_step_of(task["sumo_args"]),
    }
    result = analyse_run(
        result.states, result.collisions, summary, settings=task["settings"], neighbours=result.neighbours
    )
    return task, result


def session_step_of(sumo_args) -> float:
    """The ``--step-length`` among SUMO options (s; SUMO's default 1 s)."""
    args = list(sumo_args)
    return float(args[args.index("--step-length") + 1]) if "--step-length" in args else 1.0


def sweep_events(
    config: str | Path,
    *,
    penetration=(0.3,),
    delay=(0.3,),
    anticipation=(0.0,),
    seeds=(0,),
    end: float | None = None,
    sumo_args=("--step-length", "0.1", "--collision.mingap-factor", "0", "--collision.action", "warn"),
    settings: EventSettings | None = None,
    jobs: int = 1,
    out: str | Path | None = None,
    scheduler=None,
    resume: bool = False,
) -> EventAnalysis:
    """Plug runs over penetration × delay × anticipation × seed (network profile, example controller), events pooled.

    The runs go through the batch runner (:func:`runner.batches.driver.run_batch` with a
    :class:`runner.batches.plug.PlugSweep`): ``jobs`` local worker processes, or a
    Dask ``scheduler`` (an address or a ``distributed.Client``); into the results
    folder ``out`` (a temporary one when ``None``), which ``resume=True``
    continues. The events get the columns ``penetration``, ``delay``,
    ``anticipation``, ``seed`` (and the run's ``key``); one pooled validation
    (:func:`runner.batches.plug.pooled_events`).

    Raises
    ------
    ParameterError
        An empty axis or ``jobs < 1``.
    runner.batches.driver.BatchError
        ``out`` holds other results, the scheduler is unreachable, ...
    """
    import tempfile
    from contextlib import nullcontext

    from runner.batches.driver import run_batch
    from runner.batches.plug import PlugSweep, pooled_events

    if not (isinstance(jobs, int) and jobs >= 1):
        raise ParameterError(f"jobs must be an integer >= 1, got {jobs!r}")
    settings = EventSettings() if settings is None else settings
    spec = PlugSweep(config, tuple(penetration), tuple(delay), tuple(anticipation), tuple(seeds), end,
                     tuple(sumo_args), asdict(settings))  # fmt: skip
    with tempfile.TemporaryDirectory() if out is None else nullcontext(out) as folder:
        run_batch(
            spec, folder, jobs=None if scheduler is not None else jobs, scheduler=scheduler, resume=resume
        )
        return pooled_events(folder)
