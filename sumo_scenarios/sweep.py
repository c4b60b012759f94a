"""Sweep files (TOML): a base scenario, axes to vary, engines; expansion into runs.

A sweep file looks like this (every section is described in README.md, "Batch sweeps")::

    name = "delay-anticipation"
    engines = ["analytic", "sumo"]      # or "analytic" / "sumo"
    keep = "summary"                    # or "trajectories"

    [base]
    scenario = "table1"                 # a shipped example or a scenario file
    [base.set]                          # overrides, as dotted keys
    response.mode = "max-braking"

    [axes]
    sensing.delay = [0.0, 0.1, 0.2, 0.3]
    sensing.anticipation = { start = 0.0, stop = 2.0, step = 0.5 }   # stop included
    catalogue = { source = "default", n_sets = 50 }                  # or "default" / "sets.csv"
    seeds = [0, 1, 2]

The runs are the Cartesian product of the axes (in file order, the catalogue
and the seeds last) for every engine. Each run has a stable key: a hash of
the engine and the fully resolved scenario (every key of the scenario file,
the name excluded) with the run's seed and parameter-set index, so the same
case always gets the same key and a resumed batch can skip what is done.

Seeds drive the one random element of the model: with prediction accuracy
``p < 1`` a run's cut-in is predicted (anticipation ``φ`` applies) with
probability ``p``, otherwise ``φ = 0``. The draw is made here, from a
``numpy.random.Generator`` seeded by the run's seed and case, and the engine
gets the resolved scenario (``prediction_accuracy = 1``); the analytic and
SUMO runs of one case get the same draw.

Errors are :class:`~sumo_scenarios.files.ScenarioError` with a one-line
message naming the file, the key and the value. A value that is valid alone
but not in some combination (a lane change longer than a swept horizon) is
not an error of the file: those runs are expanded with their error text and
recorded as failed by the batch.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from numbers import Real
from pathlib import Path
from typing import Any

import numpy as np

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from acc_controller.catalogue import ParameterCatalogue
from sumo_scenarios.files import (
    SCENARIO_KEYS,
    ScenarioError,
    apply_overrides,
    example_names,
    load_catalogue,
    resolve_scenario_path,
    scenario_from_dict,
    scenario_to_dict,
)

__all__ = [
    "ENGINES",
    "KEEP_CHOICES",
    "MAX_RUNS",
    "Axis",
    "CatalogueAxis",
    "SweepSpec",
    "RunSpec",
    "load_sweep",
    "parse_sweep",
    "expand_runs",
    "iter_runs",
    "resolved_scenario_dict",
    "spec_fingerprint",
    "input_columns",
]

#: Engines a sweep can run.
ENGINES = ("analytic", "sumo")
#: What a batch keeps: the outcome row only, or the trajectories too.
KEEP_CHOICES = ("summary", "trajectories")
#: Upper bound on the number of runs of one sweep (catches a mistyped range step).
MAX_RUNS = 10_000_000
_MAX_RANGE_VALUES = 100_000
_TOP_LEVEL_KEYS = ("name", "engines", "keep", "base", "axes")
_BASE_KEYS = ("scenario", "set")
_CATALOGUE_KEYS = ("source", "n_sets", "sample_seed")
_RANGE_KEYS = ("start", "stop", "step")
#: Dotted scenario keys an axis may vary.
SWEEPABLE_KEYS = tuple(f"{s}.{k}" for s, keys in SCENARIO_KEYS.items() for k in keys)
#: Decimal digits range values are rounded to (so 0.1 + 2·0.1 is 0.3).
_RANGE_DIGITS = 12


@dataclass(frozen=True)
class Axis:
    """One swept scenario key.

    Attributes
    ----------
    key : str
        Dotted scenario key (``"sensing.delay"``), also the results column.
    values : tuple
        The values in sweep order (numbers, strings or acceleration profiles).
    """

    key: str
    values: tuple

    @property
    def column_kind(self) -> str:
        """Type of the results column: ``"float"``, ``"string"``, ``"bool"`` or ``"text"``.

        ``"text"`` holds mixed or structured values (``"instant"`` and
        durations, acceleration profiles) as text: strings as they are,
        anything else as JSON.
        """
        if all(isinstance(v, bool) for v in self.values):
            return "bool"
        if all(isinstance(v, Real) and not isinstance(v, bool) for v in self.values):
            return "float"
        if all(isinstance(v, str) for v in self.values):
            return "string"
        return "text"


@dataclass(frozen=True, eq=False)
class CatalogueAxis:
    """Controller parameter sets swept as one axis.

    Attributes
    ----------
    source : str
        ``"default"`` (the shipped catalogue) or the CSV path as written.
    path : Path or None
        The CSV read (``None`` for the default).
    n_sets : int or None
        How many sets were asked for (``None``: all).
    sample_seed : int
        Seed of the sample of ``n_sets`` sets drawn without replacement.
    indices : tuple of int
        Indices (rows of the catalogue, from 0) of the sets swept, increasing.
    catalogue : ParameterCatalogue
        The whole catalogue read.
    """

    source: str
    path: Path | None
    n_sets: int | None
    sample_seed: int
    indices: tuple[int, ...]
    catalogue: ParameterCatalogue

    def controller(self, index: int) -> dict[str, float]:
        """The ``controller`` section of set ``index`` (a catalogue row)."""
        return {c: float(getattr(self.catalogue, c)[index]) for c in SCENARIO_KEYS["controller"]}


@dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated sweep file.

    Attributes
    ----------
    name : str
        Label of the sweep.
    path : Path or None
        The file read (``None`` when parsed from text).
    source_text : str
        The TOML text, kept for the results manifest.
    base_scenario : str
        ``base.scenario`` as written.
    base_overrides : dict
        ``base.set`` as dotted keys.
    base : dict
        The validated base scenario (scenario-file shape, see
        :func:`~sumo_scenarios.files.scenario_to_dict`).
    axes : tuple of Axis
        Swept scenario keys, in file order.
    catalogue : CatalogueAxis or None
    seeds : tuple of int
        ``(0,)`` unless an axis ``seeds`` is given.
    engines : tuple of str
    keep : str
        ``"summary"`` or ``"trajectories"``.
    """

    name: str
    path: Path | None
    source_text: str
    base_scenario: str
    base_overrides: dict[str, Any]
    base: dict[str, Any]
    axes: tuple[Axis, ...]
    catalogue: CatalogueAxis | None
    seeds: tuple[int, ...]
    engines: tuple[str, ...]
    keep: str
    _cases: tuple = field(default=(), repr=False)

    @property
    def n_runs(self) -> int:
        """Number of runs the sweep expands to."""
        n = len(self.engines) * len(self.seeds)
        for axis in self.axes:
            n *= len(axis.values)
        if self.catalogue is not None:
            n *= len(self.catalogue.indices)
        return n

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description (for the manifest): base, axes and their values."""
        catalogue = None
        if self.catalogue is not None:
            c = self.catalogue
            catalogue = {
                "source": c.source,
                "path": None if c.path is None else str(c.path),
                "n_sets": c.n_sets,
                "sample_seed": c.sample_seed,
                "indices": list(c.indices),
            }
        return {
            "name": self.name,
            "path": None if self.path is None else str(self.path),
            "base_scenario": self.base_scenario,
            "base_overrides": self.base_overrides,
            "base": self.base,
            "axes": {a.key: list(a.values) for a in self.axes},
            "catalogue": catalogue,
            "seeds": list(self.seeds),
            "engines": list(self.engines),
            "keep": self.keep,
            "n_runs": self.n_runs,
        }


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run of a sweep.

    Attributes
    ----------
    index : int
        Position in the expansion (0-based).
    key : str
        Stable run key (engine + case).
    case_key : str
        Key of the case without the engine: the analytic and SUMO runs of one
        case share it.
    engine : str
    inputs : dict
        Results columns of the swept inputs: one per axis (dotted key), and
        ``param_set`` plus ``controller.*`` for a catalogue axis, ``seed`` and
        ``predicted`` (whether anticipation applies in this run).
    overrides : dict
        Dotted keys to set on the sweep's base to get the engine's scenario
        (see :func:`resolved_scenario_dict`).
    error : str or None
        Why the combination is not a valid scenario (the run is recorded as
        failed without being executed), else ``None``.
    """

    index: int
    key: str
    case_key: str
    engine: str
    inputs: dict[str, Any] = field(hash=False)
    overrides: dict[str, Any] = field(hash=False)
    error: str | None = None

    def scenario_dict(self, base: dict[str, Any]) -> dict[str, Any]:
        """The scenario dict the engine gets (see :func:`resolved_scenario_dict`)."""
        return resolved_scenario_dict(base, self.overrides)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file.

    Parameters
    ----------
    path : str or Path
        The TOML file. ``base.scenario`` and a catalogue path are looked up
        relative to the file's folder first.

    Raises
    ------
    ScenarioError
        One line naming the file, the key and the value.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read sweep file: {exc}") from None
    return parse_sweep(text, path=path)


def parse_sweep(text: str, path: Path | None = None) -> SweepSpec:
    """Validate sweep TOML text (see :func:`load_sweep`)."""
    label = str(path) if path is not None else "sweep"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{label}: not valid TOML: {exc}") from None
    folder = path.parent if path is not None else Path.cwd()
    try:
        return _build_spec(data, text, path, folder)
    except ScenarioError as exc:
        raise ScenarioError(f"{label}: {exc}") from None


def _build_spec(data: dict[str, Any], text: str, path: Path | None, folder: Path) -> SweepSpec:
    for key in data:
        if key not in _TOP_LEVEL_KEYS:
            raise ScenarioError(f"unknown key {key!r}; expected one of {', '.join(_TOP_LEVEL_KEYS)}")
    name = data.get("name", path.stem if path is not None else "sweep")
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"name must be a non-empty string, got {name!r}")
    engines = _engines(data.get("engines", "analytic"))
    keep = data.get("keep", "summary")
    if keep not in KEEP_CHOICES:
        raise ScenarioError(f"keep must be one of {', '.join(map(repr, KEEP_CHOICES))}, got {keep!r}")

    base_table = data.get("base")
    if not isinstance(base_table, dict):
        raise ScenarioError(
            "a [base] table with scenario = <shipped example or scenario file> is required"
            if base_table is None
            else f"base must be a table, got {base_table!r}"
        )
    for key in base_table:
        if key not in _BASE_KEYS:
            raise ScenarioError(f"unknown key base.{key}; expected base.scenario or base.set")
    base_scenario = base_table.get("scenario")
    if not isinstance(base_scenario, str) or not base_scenario:
        raise ScenarioError(
            f"base.scenario must name a shipped example ({', '.join(example_names())}) "
            f"or a scenario file, got {base_scenario!r}"
        )
    scenario_path = _find_file(base_scenario, folder)
    set_table = base_table.get("set", {})
    if not isinstance(set_table, dict):
        raise ScenarioError(f"base.set must be a table of dotted keys, got {set_table!r}")
    overrides = _flatten("base.set", set_table, allow_name=True)
    base_path = resolve_scenario_path(scenario_path)
    try:
        base_data = tomllib.loads(base_path.read_text(encoding="utf-8"))
        base_data = apply_overrides(base_data, overrides)
        base = scenario_to_dict(scenario_from_dict(base_data, default_name=base_path.stem))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"base.scenario {base_path}: not valid TOML: {exc}") from None
    except ScenarioError as exc:
        raise ScenarioError(f"base ({base_scenario} with base.set): {exc}") from None

    axes_table = data.get("axes", {})
    if not isinstance(axes_table, dict):
        raise ScenarioError(f"axes must be a table, got {axes_table!r}")
    catalogue = None
    seeds: tuple[int, ...] = (0,)
    scenario_axes: dict[str, Any] = {}
    for key, value in axes_table.items():
        if key == "catalogue":
            catalogue = _catalogue_axis(value, folder)
        elif key == "seeds":
            seeds = _seeds(value)
        else:
            for dotted, raw in _flatten("axes", {key: value}).items():
                if dotted in scenario_axes:
                    raise ScenarioError(f"axes.{dotted} is given twice")
                scenario_axes[dotted] = raw
    axes = tuple(_axis(key, raw) for key, raw in scenario_axes.items())
    if catalogue is not None:
        clash = [a.key for a in axes if a.key.startswith("controller.")]
        clash += [k for k in overrides if k.startswith("controller.")]
        if clash:
            raise ScenarioError(
                f"{clash[0]} cannot be swept or set together with axes.catalogue "
                "(a catalogue set gives every controller.* key)"
            )
    spec = SweepSpec(
        name=name,
        path=path,
        source_text=text,
        base_scenario=base_scenario,
        base_overrides=overrides,
        base=base,
        axes=axes,
        catalogue=catalogue,
        seeds=seeds,
        engines=engines,
        keep=keep,
    )
    if spec.n_runs > MAX_RUNS:
        raise ScenarioError(f"the sweep expands to {spec.n_runs} runs, more than the limit {MAX_RUNS}")
    object.__setattr__(spec, "_cases", tuple(_cases(spec)))
    return spec


def _engines(value: Any) -> tuple[str, ...]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not items:
        raise ScenarioError(f"engines must be 'analytic', 'sumo' or a list of them, got {value!r}")
    for item in items:
        if item not in ENGINES:
            raise ScenarioError(f"engines: unknown engine {item!r}; expected one of {', '.join(ENGINES)}")
    if len(set(items)) != len(items):
        raise ScenarioError(f"engines lists an engine twice: {value!r}")
    return tuple(items)


def _find_file(name: str, folder: Path) -> str:
    """``name`` relative to the sweep file's folder if a file is there, else as given."""
    candidate = folder / name
    return str(candidate) if candidate.is_file() else name


def _flatten(where: str, table: dict[str, Any], allow_name: bool = False) -> dict[str, Any]:
    """Dotted keys from a table written with quoted (``"a.b" = v``) or TOML dotted keys."""
    flat: dict[str, Any] = {}
    for key, value in table.items():
        if key in SCENARIO_KEYS and isinstance(value, dict):
            items = [(f"{key}.{sub}", v) for sub, v in value.items()]
        else:
            items = [(key, value)]
        for dotted, v in items:
            if dotted == "name" and allow_name:
                flat[dotted] = v
                continue
            if dotted not in SWEEPABLE_KEYS:
                hint = "" if allow_name else ", catalogue, seeds"
                raise ScenarioError(
                    f"unknown key {where}.{dotted}; expected a dotted scenario key "
                    f"({', '.join(SWEEPABLE_KEYS)}{hint})"
                )
            if dotted in flat:
                raise ScenarioError(f"{where}.{dotted} is given twice")
            flat[dotted] = v
    return flat


def _axis(key: str, raw: Any) -> Axis:
    where = f"axes.{key}"
    if isinstance(raw, dict):
        values = _range(where, raw)
    elif isinstance(raw, list):
        values = tuple(raw)
    else:
        raise ScenarioError(f"{where} must be a list of values or a range {{start, stop, step}}, got {raw!r}")
    if not values:
        raise ScenarioError(f"{where} has no values")
    try:
        canonical = [_canonical_json(v) for v in values]
    except (TypeError, ValueError):
        raise ScenarioError(
            f"{where} values must be finite numbers, strings or lists of them, got {list(values)!r}"
        ) from None
    if len(set(canonical)) != len(canonical):
        dup = next(v for v, c in zip(values, canonical) if canonical.count(c) > 1)
        raise ScenarioError(f"{where} lists the value {dup!r} twice")
    return Axis(key=key, values=values)


def _range(where: str, raw: dict[str, Any]) -> tuple:
    unknown = [k for k in raw if k not in _RANGE_KEYS]
    missing = [k for k in _RANGE_KEYS if k not in raw]
    if unknown or missing:
        raise ScenarioError(
            f"{where}: a range needs exactly start, stop, step; "
            + (f"unknown {', '.join(unknown)}" if unknown else f"missing {', '.join(missing)}")
        )
    for k in _RANGE_KEYS:
        v = raw[k]
        if isinstance(v, bool) or not isinstance(v, Real) or not math.isfinite(v):
            raise ScenarioError(f"{where}.{k} must be a finite number, got {v!r}")
    start, stop, step = (raw[k] for k in _RANGE_KEYS)
    if not step > 0:
        raise ScenarioError(f"{where}.step must be > 0, got {step!r}")
    if not stop >= start:
        raise ScenarioError(f"{where}.stop must be >= start ({start!r}), got {stop!r}")
    count = math.floor((stop - start) / step + 1e-9) + 1
    if count > _MAX_RANGE_VALUES:
        raise ScenarioError(
            f"{where}: range gives {count} values, more than {_MAX_RANGE_VALUES}; is the step right?"
        )
    if all(isinstance(raw[k], int) for k in _RANGE_KEYS):
        return tuple(int(start + i * step) for i in range(count))
    return tuple(round(start + i * step, _RANGE_DIGITS) for i in range(count))


def _seeds(raw: Any) -> tuple[int, ...]:
    values = _range("axes.seeds", raw) if isinstance(raw, dict) else raw
    if not isinstance(values, (list, tuple)) or not values:
        raise ScenarioError(f"axes.seeds must be a list of integers or a range, got {raw!r}")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ScenarioError(f"axes.seeds must hold integers >= 0, got {v!r}")
    if len(set(values)) != len(values):
        raise ScenarioError(f"axes.seeds lists a seed twice: {list(values)!r}")
    return tuple(values)


def _catalogue_axis(raw: Any, folder: Path) -> CatalogueAxis:
    table = {"source": raw} if isinstance(raw, str) else raw
    if not isinstance(table, dict):
        raise ScenarioError(
            f"axes.catalogue must be 'default', a CSV path or a table {{source, n_sets, sample_seed}}, "
            f"got {raw!r}"
        )
    for key in table:
        if key not in _CATALOGUE_KEYS:
            raise ScenarioError(
                f"unknown key axes.catalogue.{key}; expected one of {', '.join(_CATALOGUE_KEYS)}"
            )
    source = table.get("source", "default")
    if not isinstance(source, str) or not source:
        raise ScenarioError(f"axes.catalogue.source must be 'default' or a CSV path, got {source!r}")
    if source == "default":
        csv_path = None
    else:
        csv_path = Path(source) if Path(source).is_absolute() else folder / source
        if not csv_path.is_file():
            raise ScenarioError(f"axes.catalogue.source: no such catalogue file {source!r}")
    try:
        catalogue = load_catalogue(csv_path)
    except ScenarioError as exc:
        raise ScenarioError(f"axes.catalogue: {exc}") from None
    size = len(catalogue)
    n_sets = table.get("n_sets")
    if n_sets is not None and (isinstance(n_sets, bool) or not isinstance(n_sets, int) or n_sets < 1):
        raise ScenarioError(f"axes.catalogue.n_sets must be an integer >= 1, got {n_sets!r}")
    if n_sets is not None and n_sets > size:
        raise ScenarioError(f"axes.catalogue.n_sets is {n_sets} but the catalogue has {size} sets")
    sample_seed = table.get("sample_seed", 0)
    if isinstance(sample_seed, bool) or not isinstance(sample_seed, int) or sample_seed < 0:
        raise ScenarioError(f"axes.catalogue.sample_seed must be an integer >= 0, got {sample_seed!r}")
    if n_sets is None or n_sets == size:
        indices = tuple(range(size))
    else:
        rng = np.random.default_rng(sample_seed)
        indices = tuple(int(i) for i in np.sort(rng.choice(size, size=n_sets, replace=False)))
    return CatalogueAxis(
        source=source,
        path=csv_path,
        n_sets=n_sets,
        sample_seed=sample_seed,
        indices=indices,
        catalogue=catalogue,
    )


def _canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _get(data: dict[str, Any], dotted: str) -> Any:
    section, _, key = dotted.partition(".")
    return data[section][key]


def resolved_scenario_dict(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """The scenario dict an engine gets: ``base`` with a run's dotted ``overrides`` set."""
    return apply_overrides(base, overrides)


def input_columns(spec: SweepSpec) -> list[tuple[str, str]]:
    """The results columns of the swept inputs with their kinds (see :attr:`RunSpec.inputs`).

    Kinds: ``"float"``, ``"string"``, ``"text"``, ``"bool"`` (see
    :attr:`Axis.column_kind`) and ``"int"`` (``param_set``, ``seed``).
    """
    columns = [(a.key, a.column_kind) for a in spec.axes]
    if spec.catalogue is not None:
        columns.append(("param_set", "int"))
        columns += [(f"controller.{c}", "float") for c in SCENARIO_KEYS["controller"]]
    return [*columns, ("seed", "int"), ("predicted", "bool")]


def _column_value(value: Any, kind: str) -> Any:
    """A swept value as stored in its results column (see :attr:`Axis.column_kind`)."""
    if kind == "float":
        return float(value)
    if kind in ("bool", "string") or isinstance(value, str):
        return value
    return _canonical_json(value)


@dataclass
class _Case:
    """A combination of the scenario axes, validated once."""

    overrides: dict[str, Any]
    inputs: dict[str, Any]
    text: str
    accuracy: float
    error: str | None


def _cases(spec: SweepSpec) -> list[_Case]:
    """Every combination of the scenario axes, validated; raise for a value never valid.

    ``text`` is the canonical JSON of the case's scenario without its name (and
    without its controller when a catalogue gives it).
    """
    keys = [a.key for a in spec.axes]
    cases = []
    valid_somewhere: dict[tuple[int, int], bool] = {}
    first_error: dict[tuple[int, int], str] = {}
    for combo in itertools.product(*(range(len(a.values)) for a in spec.axes)):
        values = tuple(a.values[i] for a, i in zip(spec.axes, combo))
        overrides = dict(zip(keys, values))
        data = apply_overrides(spec.base, overrides)
        try:
            data = scenario_to_dict(scenario_from_dict(data, default_name=spec.base["name"]))
            error = None
            stored = [_get(data, k) for k in keys]
        except ScenarioError as exc:
            error = str(exc)
            stored = list(values)
        for axis_index, value_index in enumerate(combo):
            slot = (axis_index, value_index)
            valid_somewhere[slot] = valid_somewhere.get(slot, False) or error is None
            if error is not None:
                first_error.setdefault(slot, error)
        data.pop("name", None)
        if spec.catalogue is not None:
            data.pop("controller", None)
        inputs = {a.key: _column_value(v, a.column_kind) for a, v in zip(spec.axes, stored)}
        accuracy = data["sensing"]["prediction_accuracy"] if error is None else 1.0
        cases.append(_Case(overrides, inputs, _canonical_json(data), accuracy, error))
    for (axis_index, value_index), ok in valid_somewhere.items():
        if not ok:
            axis = spec.axes[axis_index]
            raise ScenarioError(
                f"axes.{axis.key} value {axis.values[value_index]!r} gives no valid scenario: "
                f"{first_error[(axis_index, value_index)]}"
            )
    return cases


def _predicted(seed: int, case_key: str, accuracy: float) -> bool:
    """Whether the cut-in is predicted in this run (probability ``accuracy``)."""
    if accuracy >= 1.0:
        return True
    rng = np.random.default_rng([seed, int(case_key, 16)])
    return bool(rng.random() < accuracy)


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:20]


def expand_runs(spec: SweepSpec) -> list[RunSpec]:
    """Every run of the sweep as a list (see :func:`iter_runs`)."""
    return list(iter_runs(spec))


def iter_runs(spec: SweepSpec) -> Iterator[RunSpec]:
    """Every run of the sweep, lazily, in a stable order with unique keys.

    Order: engines outermost, then the scenario axes (file order, last
    fastest), the catalogue sets, the seeds. The case key is the SHA-256 of
    the case's fully resolved scenario (name excluded; canonical JSON with
    sorted keys and shortest float repr), its parameter-set index and seed;
    the run key that of the engine and the case key.

    An axis value that gives no valid scenario in any combination is an
    error of the file, raised by :func:`load_sweep`.
    """
    cases = spec._cases
    if spec.catalogue is not None:
        sets = [
            (i, spec.catalogue.controller(i), _canonical_json(spec.catalogue.controller(i)))
            for i in spec.catalogue.indices
        ]
    else:
        sets = [(None, None, "null")]
    return _generate(spec, cases, sets)


def _generate(spec: SweepSpec, cases: tuple[_Case, ...], sets: list[tuple]) -> Iterator[RunSpec]:
    index = 0
    for engine in spec.engines:
        for case in cases:
            for param_set, controller, controller_text in sets:
                for seed in spec.seeds:
                    case_key = _digest(f"{case.text}|{controller_text}|{param_set}|{seed}")
                    key = _digest(f"{engine}|{case_key}")
                    overrides = dict(case.overrides)
                    inputs = dict(case.inputs)
                    if controller is not None:
                        inputs["param_set"] = param_set
                        for k, v in controller.items():
                            inputs[f"controller.{k}"] = v
                            overrides[f"controller.{k}"] = v
                    inputs["seed"] = seed
                    predicted = _predicted(seed, case_key, case.accuracy)
                    if case.accuracy < 1.0:
                        overrides["sensing.prediction_accuracy"] = 1.0
                        if not predicted:
                            overrides["sensing.anticipation"] = 0.0
                    inputs["predicted"] = predicted
                    yield RunSpec(index, key, case_key, engine, inputs, overrides, case.error)
                    index += 1


def spec_fingerprint(spec: SweepSpec, normalise_numbers: bool = True) -> str:
    """A key of everything that decides the runs and their rows.

    The resolved base scenario (without its name), the axes and their values,
    the parameter sets swept (their values), the seeds, the engines and what
    is kept; not the sweep's name, file, comments or the spelling of keys or
    numbers (``0`` is ``0.0``). ``normalise_numbers=False`` gives the key of
    cutin-acc 0.2.0 and earlier, which told ``0`` from ``0.0``.
    """
    base = {k: v for k, v in spec.base.items() if k != "name"}
    sets = None
    if spec.catalogue is not None:
        sets = [[i, spec.catalogue.controller(i)] for i in spec.catalogue.indices]
    described = {
        "base": base,
        "axes": [[a.key, list(a.values)] for a in spec.axes],
        "catalogue": sets,
        "seeds": list(spec.seeds),
        "engines": list(spec.engines),
        "keep": spec.keep,
    }
    return _digest(_canonical_json(_whole_floats_as_ints(described) if normalise_numbers else described))


def _whole_floats_as_ints(obj: Any) -> Any:
    """``obj`` with every whole-number float as an int: ``0`` and ``0.0`` in a sweep file are the same sweep.

    Ints are left alone, so seeds and set indices keep their exact values.
    """
    if isinstance(obj, float):
        return int(obj) if obj.is_integer() else obj
    if isinstance(obj, dict):
        return {k: _whole_floats_as_ints(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_whole_floats_as_ints(v) for v in obj]
    return obj
