"""The ``cutin-acc`` command line.

Every sub-command lives in its own module under :mod:`runner.commands` and
provides ``add_parser(subparsers)`` (which registers its parser and sets
``func``). User errors (bad files, keys, values) print one line to stderr and
exit with code 2; no traceback.
"""

from __future__ import annotations

import argparse
import sys

from acc_controller.validation import ParameterError
from runner.commands import (
    analytic,
    batch,
    compare,
    envelope,
    events,
    plug,
    report,
    reproduce,
    run,
    stability,
)
from runner.commands.common import UserError
from sumo_scenarios.files import ScenarioError

__all__ = ["main", "build_parser", "UserError"]

#: The sub-command modules, in the order ``--help`` lists them.
COMMANDS = (analytic, run, compare, stability, batch, report, reproduce, envelope, plug, events)


class _OneLineErrors(argparse.ArgumentParser):
    """Argument errors in one line (``cutin-acc run: error: ...``), exit code 2, like every user error.

    Sub-command parsers are of the same class (argparse makes them with the parent's).
    """

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every sub-command."""
    parser = _OneLineErrors(
        prog="cutin-acc",
        description=(
            "Safety of Adaptive Cruise Control under cut-ins: sensing delay, "
            "anticipation, an exact analytic engine and a SUMO microsimulation."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in COMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``cutin-acc`` console script."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    # Everything after "--" is SUMO's (``cutin-acc plug CFG ... -- --step-length 0.1``).
    sumo_args: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, sumo_args = argv[:cut], argv[cut + 1 :]
    args = parser.parse_args(argv)
    if sumo_args and not hasattr(args, "sumo_args"):
        parser.error(f"{args.command} passes no options to SUMO (only plug takes '-- SUMO options')")
    if hasattr(args, "sumo_args"):
        args.sumo_args = sumo_args
    try:
        return int(args.func(args) or 0)
    except (UserError, ScenarioError, ParameterError, FileNotFoundError) as exc:
        print(f"cutin-acc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cutin-acc {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
