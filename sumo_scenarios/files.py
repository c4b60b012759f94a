"""Scenario files (TOML) and parameter catalogues (CSV): reading and validation.

A scenario file has the sections of docs/design.md §4.1; every key is optional and
takes the default of :class:`~sumo_scenarios.scenario.Scenario`. Unknown keys,
wrong types, non-finite numbers and impossible values raise
:class:`ScenarioError`, whose one-line message names the file, the dotted key,
the value and what was expected.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from acc_controller.catalogue import CATALOGUE_COLUMNS, ParameterCatalogue
from acc_controller.parameters import (
    ControllerParams,
    ResponseParams,
    SensingParams,
    VehicleParams,
)
from acc_controller.validation import ParameterError
from sumo_scenarios.scenario import Manoeuvre, Scenario, TimeGrid

__all__ = [
    "ScenarioError",
    "SCENARIO_KEYS",
    "SECTION_TYPES",
    "example_names",
    "resolve_scenario_path",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "parse_overrides",
    "apply_overrides",
    "load_catalogue",
    "parse_catalogue_csv",
    "default_catalogue_path",
    "SHIPPED_CATALOGUES",
    "shipped_catalogue_path",
]


class ScenarioError(ValueError):
    """A scenario file, an override or a catalogue is invalid."""


#: The object each section of a scenario file builds (``None``: the section sets
#: :class:`~sumo_scenarios.scenario.Scenario`'s own fields), in the file's order.
SECTION_TYPES: dict[str, type | None] = {
    "time": TimeGrid,
    "follower": None,
    "leader": Manoeuvre,
    "cutin": Manoeuvre,
    "controller": ControllerParams,
    "sensing": SensingParams,
    "response": ResponseParams,
    "vehicle": VehicleParams,
}
#: Fields of a section's object that its file section does not hold: the original leader changes no lane.
_LEFT_OUT = {"leader": ("lane_change",)}
#: Keys of the ``follower`` section and the :class:`Scenario` fields they set.
_FOLLOWER_KEYS = {"speed": "follower_speed"}


def _section_keys(section: str) -> dict[str, str]:
    """The keys of one section and the constructor field each feeds, from the dataclass."""
    cls = SECTION_TYPES[section]
    if cls is None:
        return dict(_FOLLOWER_KEYS)
    return {f.name: f.name for f in fields(cls) if f.name not in _LEFT_OUT.get(section, ())}


#: Every key a scenario file may hold, per section, with the constructor field it feeds
#: (derived from the dataclasses of :data:`SECTION_TYPES`).
SCENARIO_KEYS: dict[str, dict[str, str]] = {section: _section_keys(section) for section in SECTION_TYPES}
_TOP_LEVEL = ("name",)


def example_names() -> list[str]:
    """Names of the scenario files shipped with the package (without ``.toml``)."""
    folder = resources.files("sumo_scenarios") / "examples"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """A path to a scenario file: an existing path, or the name of a shipped example."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    name = str(name_or_path)
    if name.endswith(".toml"):
        name = name[:-5]
    if name in example_names():
        return Path(str(resources.files("sumo_scenarios") / "examples" / f"{name}.toml"))
    raise ScenarioError(
        f"scenario {str(name_or_path)!r} is neither a file nor a shipped example "
        f"({', '.join(example_names())})"
    )


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read, override and validate a scenario file.

    Parameters
    ----------
    name_or_path : str or Path
        A TOML file, or the name of a shipped example (see :func:`example_names`).
    overrides : dict, optional
        Dotted keys to values (``{"sensing.delay": 0.3}``), applied before validation.

    Raises
    ------
    ScenarioError
        With a one-line message naming the file and the offending key.
    """
    path = resolve_scenario_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read: {exc}") from None
    if overrides:
        data = apply_overrides(data, overrides)
    try:
        return scenario_from_dict(data, default_name=path.stem)
    except ScenarioError as exc:
        raise ScenarioError(f"{path.name}: {exc}") from None


def scenario_from_dict(data: dict[str, Any], default_name: str = "scenario") -> Scenario:
    """Validate a nested dict with the scenario file's shape into a :class:`Scenario`."""
    for key in data:
        if key not in SCENARIO_KEYS and key not in _TOP_LEVEL:
            raise ScenarioError(
                f"unknown key {key!r}; expected one of {', '.join((*_TOP_LEVEL, *SCENARIO_KEYS))}"
            )
    name = data.get("name", default_name)
    if not isinstance(name, str):
        raise ScenarioError(f"name must be a string, got {name!r}")
    sections: dict[str, dict[str, Any]] = {}
    for section, keys in SCENARIO_KEYS.items():
        table = data.get(section, {})
        if not isinstance(table, dict):
            raise ScenarioError(f"{section} must be a table, got {table!r}")
        for key in table:
            if key not in keys:
                raise ScenarioError(
                    f"unknown key {section}.{key}; expected one of "
                    f"{', '.join(f'{section}.{k}' for k in keys)}"
                )
        sections[section] = {keys[k]: v for k, v in table.items()}

    def build(section: str, factory, **fixed):
        try:
            return factory(**fixed, **sections[section])
        except ParameterError as exc:
            raise ScenarioError(f"{section}.{exc}") from None

    if "controller" in data:
        defaults = Scenario().controller
        merged = {k: getattr(defaults, k) for k in SCENARIO_KEYS["controller"]}
        merged.update(sections["controller"])
        sections["controller"] = merged
    built = {
        section: build(section, cls)
        for section, cls in SECTION_TYPES.items()
        if cls is not None and (section != "controller" or "controller" in data)
    }
    try:
        return Scenario(
            name=name,
            **built,
            **sections["follower"],
        )
    except ParameterError as exc:
        message = str(exc)
        if not message.startswith(("follower.", "leader.", "cutin.")):
            message = f"scenario: {message}"
        raise ScenarioError(message) from None


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The scenario as a nested dict with the file's shape (round-trips through TOML)."""
    data: dict[str, Any] = {"name": scenario.name}
    for section, keys in SCENARIO_KEYS.items():
        owner = scenario if SECTION_TYPES[section] is None else getattr(scenario, section)
        data[section] = {key: _file_value(getattr(owner, name)) for key, name in keys.items()}
    return data


def _file_value(value: Any) -> Any:
    """A field's value as the file holds it: an acceleration profile as a list of pairs."""
    if isinstance(value, tuple):
        return [list(piece) for piece in value]
    return value


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """Parse ``KEY=VALUE`` strings; a value is read as TOML, else kept as a string.

    ``sensing.delay=0.3`` gives a float, ``cutin.accel=[[0.0,-2.0]]`` a list and
    ``response.mode=max-braking`` the string ``"max-braking"``.
    """
    overrides: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        overrides[key] = value
    return overrides


def apply_overrides(data: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``data`` with dotted keys set; unknown keys raise :class:`ScenarioError`."""
    result = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for dotted, value in overrides.items():
        if dotted in _TOP_LEVEL:
            result[dotted] = value
            continue
        section, _, key = dotted.partition(".")
        if section not in SCENARIO_KEYS or key not in SCENARIO_KEYS[section]:
            known = [f"{s}.{k}" for s, keys in SCENARIO_KEYS.items() for k in keys]
            raise ScenarioError(f"unknown key {dotted!r} in --set; known keys: {', '.join(known)}")
        table = result.setdefault(section, {})
        if not isinstance(table, dict):
            raise ScenarioError(f"{section} must be a table, got {table!r}")
        table[key] = value
    return result


def default_catalogue_path() -> Path:
    """The shipped default catalogue (see ``scripts/make_catalogue.py``)."""
    return Path(str(resources.files("acc_controller") / "data" / "default_catalogue.csv"))


#: The shipped catalogues by name: ``default`` (the documented distribution) and ``fitted`` (its
#: gains' spread fitted to the study's 208/334 sets stable at θ = 0.3 s; ``scripts/make_catalogue.py``).
SHIPPED_CATALOGUES = {"default": "default_catalogue.csv", "fitted": "fitted_catalogue.csv"}


def shipped_catalogue_path(name: str) -> Path:
    """The shipped catalogue ``name`` (a key of :data:`SHIPPED_CATALOGUES`)."""
    if name not in SHIPPED_CATALOGUES:
        raise ScenarioError(f"no shipped catalogue {name!r}; expected one of {', '.join(SHIPPED_CATALOGUES)}")
    return Path(str(resources.files("acc_controller") / "data" / SHIPPED_CATALOGUES[name]))


def load_catalogue(path: str | Path | None = None) -> ParameterCatalogue:
    """Read a catalogue CSV with header ``ks,kv,ka,lag,time_gap,standstill``.

    Parameters
    ----------
    path : str or Path, optional
        The CSV; the shipped default catalogue when omitted.
    """
    path = default_catalogue_path() if path is None else Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read catalogue: {exc}") from None
    try:
        return parse_catalogue_csv(text)
    except (ScenarioError, ParameterError) as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def parse_catalogue_csv(text: str) -> ParameterCatalogue:
    """Parse catalogue CSV text (header row, then one parameter set per row)."""
    rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
    if not rows:
        raise ScenarioError(f"catalogue is empty; expected a header {','.join(CATALOGUE_COLUMNS)} and rows")
    header = [h.strip() for h in rows[0]]
    if sorted(header) != sorted(CATALOGUE_COLUMNS) or len(header) != len(CATALOGUE_COLUMNS):
        raise ScenarioError(
            f"catalogue header must be {','.join(CATALOGUE_COLUMNS)} (any order), got {','.join(header)}"
        )
    if len(rows) == 1:
        raise ScenarioError("catalogue has a header but no parameter sets")
    values: dict[str, list[float]] = {h: [] for h in header}
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ScenarioError(f"catalogue line {line}: expected {len(header)} values, got {len(row)}")
        for h, cell in zip(header, row):
            try:
                number = float(cell)
            except ValueError:
                raise ScenarioError(
                    f"catalogue line {line}: {h} must be a number, got {cell.strip()!r}"
                ) from None
            if not math.isfinite(number):
                raise ScenarioError(f"catalogue line {line}: {h} must be finite, got {cell.strip()!r}")
            values[h].append(number)
    try:
        return ParameterCatalogue.from_columns(values)
    except ParameterError as exc:
        raise ScenarioError(str(exc)) from None


def with_controller(scenario: Scenario, params: ControllerParams) -> Scenario:
    """``scenario`` with another controller parameter set."""
    return replace(scenario, controller=params)
