"""Options and output helpers shared by the sub-commands."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from analysis.engine.outcome import finite_or_none
from sumo_scenarios.files import example_names, load_scenario, parse_overrides
from sumo_scenarios.scenario import Scenario

__all__ = [
    "UserError",
    "output_folder",
    "resume_command",
    "DPI_RANGE",
    "add_dpi_argument",
    "add_scenario_arguments",
    "add_set_argument",
    "scenario_from_args",
    "print_json",
    "json_ready",
]


#: Smallest and largest ``--dpi`` of a figure (at 100000 dpi one figure needs terabytes).
DPI_RANGE = (10, 1200)


class UserError(Exception):
    """An error in what the user asked for; reported in one line, exit code 2.

    Defined here, not in :mod:`runner.cli`, so that it is one class also when
    the command line runs as ``python -m runner.cli`` (module ``__main__``).
    """


def output_folder(path: str | Path, option: str = "--out") -> Path:
    """An output folder, created later (when there is something to write).

    Parameters
    ----------
    path : str or Path
        The folder; it may be missing, with missing parents.
    option : str
        How the error names it (the command-line option).

    Returns
    -------
    Path

    Raises
    ------
    UserError
        ``path`` is an existing file, or lies inside one (``afile/sub``).
    """
    folder = Path(path)
    for ancestor in (folder, *folder.parents):
        if ancestor.is_dir():
            break
        if ancestor.exists():
            what = "exists and is not a folder" if ancestor == folder else f"is inside {ancestor}, a file"
            raise UserError(f"{option} {path} {what}")
    return folder


def resume_command(spec: str | Path, out: str | Path) -> str:
    """The command that continues the batch of sweep file ``spec`` in ``out``."""
    return f"cutin-acc batch {spec} --out {out} --resume"


def _dpi(text: str) -> int:
    """``--dpi``: an integer in :data:`DPI_RANGE`."""
    try:
        dpi = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not DPI_RANGE[0] <= dpi <= DPI_RANGE[1]:
        raise argparse.ArgumentTypeError(f"must be from {DPI_RANGE[0]} to {DPI_RANGE[1]}, got {dpi}")
    return dpi


def add_dpi_argument(parser: argparse.ArgumentParser) -> None:
    """``--dpi N`` (default 120), refused by argparse outside :data:`DPI_RANGE`."""
    low, high = DPI_RANGE
    parser.add_argument(
        "--dpi", type=_dpi, default=120, help=f"resolution of the PNG figures, {low} to {high} (default 120)"
    )


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """``SCENARIO``, ``--set KEY=VALUE`` and ``--json``."""
    parser.add_argument(
        "scenario",
        metavar="SCENARIO",
        help=f"a scenario TOML file, or a shipped example: {', '.join(example_names())}",
    )
    add_set_argument(
        parser,
        "override a dotted scenario key; VALUE is read as TOML, else as a string "
        "(e.g. --set sensing.delay=0.3 --set response.mode=max-braking "
        "--set response.max_braking=-3.5 --set 'cutin.accel=[[0.0,-2.0]]')",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def add_set_argument(parser: argparse.ArgumentParser, help: str) -> None:
    """``--set KEY=VALUE`` (repeatable) into ``args.overrides``."""
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=help
    )


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Load the scenario named on the command line with its ``--set`` overrides."""
    return load_scenario(args.scenario, parse_overrides(args.overrides))


def json_ready(value: Any) -> Any:
    """``value`` with non-finite floats as ``None`` (strict JSON), containers walked."""
    if isinstance(value, float):
        return finite_or_none(value)
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    return value


def print_json(obj: dict) -> None:
    """Print ``obj`` as one JSON object (non-finite floats become null)."""
    json.dump(json_ready(obj), sys.stdout, indent=2)
    sys.stdout.write("\n")
