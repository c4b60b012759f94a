"""``cutin-acc batch``: run a sweep headless on local processes or a Dask cluster."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from contextlib import contextmanager

__all__ = ["add_parser", "run"]

_EPILOG = """\
examples:
  cutin-acc batch examples/sweep_small.toml --out results/small
  cutin-acc batch sweep.toml --out results/big --jobs 8
  cutin-acc batch sweep.toml --out results/big --resume        # after an interrupt
  cutin-acc batch sweep.toml --out results/big --scheduler tcp://head-node:8786
  cutin-acc report results/big
  cutin-acc batch plug-sweep.toml --out results/plug  # a [plug] table: plug runs, events pooled

The sweep file format, the results table and how to run a Dask cluster are
described in docs/batch.md.
"""

#: Axes with more values than this are left out of the printed summary (see `cutin-acc report`).
_MAX_SUMMARY_VALUES = 25


def add_parser(subparsers) -> None:
    """Register ``batch``."""
    parser = subparsers.add_parser(
        "batch",
        help="run a sweep of cut-ins (analytic and/or SUMO) into a resumable Parquet results folder",
        description=(
            "Expand a sweep file (a base scenario, axes over scenario keys, a parameter catalogue, "
            "seeds; engines analytic and/or sumo) into runs with stable keys and run them: on a "
            "local process pool, or on a Dask distributed cluster with --scheduler. Results go to "
            "DIR as Parquet parts written atomically, with a manifest (sweep, software and SUMO "
            "versions). A failing run is recorded with status 'failed' and its error; the batch "
            "goes on. After an interrupt, --resume runs only what is missing."
        ),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("spec", metavar="SPEC", help="the sweep file (TOML)")
    parser.add_argument("--out", required=True, metavar="DIR", help="results folder (created if missing)")
    parser.add_argument(
        "--jobs",
        type=int,
        metavar="N",
        help="local worker processes (default: the usable CPUs); not with --scheduler",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on a Dask distributed cluster, e.g. tcp://head-node:8786 (see docs/batch.md, section 'On a Dask cluster')",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the batch in DIR: skip the runs it already holds (the sweep must be the same)",
    )
    parser.add_argument(
        "--no-packing",
        action="store_true",
        help="one SUMO simulation per run (default: cut-ins sharing time grid, sensing and response "
        "are packed into shared simulations, with identical results and 3-8x the throughput)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.set_defaults(func=run)


class _ProgressBar:
    """A tqdm bar with rate and ETA, and the failed-run count."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.bar = None
        self.failed = 0

    def start(self, total: int, already_done: int) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        self.bar = tqdm(
            total=total,
            unit="run",
            desc="batch",
            file=sys.stderr,
            dynamic_ncols=True,
            smoothing=0.05,
            postfix={"failed": 0, "done before": already_done} if already_done else {"failed": 0},
        )

    def advance(self, n_ok: int, n_failed: int) -> None:
        if self.bar is None:
            return
        if n_failed:
            self.failed += n_failed
            self.bar.set_postfix(failed=self.failed, refresh=False)
        self.bar.update(n_ok + n_failed)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@contextmanager
def _interrupt_on_sigterm():
    """SIGTERM (``kill``, a cluster's job manager) ends the batch like Ctrl-C: finished rows are saved."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run(args: argparse.Namespace) -> int:
    """Run ``batch``."""
    from runner.commands.common import UserError, output_folder, resume_command

    output_folder(args.out)  # before any work starts
    if args.scheduler is None:
        from runner.batches.worker_start import start_worker_server

        # The local pool's fork server loads the worker code while this process imports the driver
        # (runner/batches/worker_start.py).
        start_worker_server()
    from runner.batches.driver import BatchError, run_batch
    from runner.batches.store import CorruptResultsError
    from sumo_scenarios.sweep import load_sweep

    if args.jobs is not None and args.scheduler is not None:
        raise UserError("--jobs and --scheduler exclude each other (Dask workers set their own processes)")
    if args.jobs is not None and args.jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {args.jobs}")
    from acc_controller.validation import ParameterError
    from runner.batches.plug import load_plug_sweep

    try:
        spec = load_plug_sweep(
            args.spec
        )  # a plug sweep (a [plug] table): cutin-acc plug runs and their events
    except ParameterError as exc:
        raise UserError(str(exc)) from None
    if spec is None:
        spec = load_sweep(args.spec)
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.WARNING, format="cutin-acc batch: %(levelname)s: %(message)s")
    progress = _ProgressBar(enabled=not args.no_progress)
    try:
        with _interrupt_on_sigterm():
            summary = run_batch(
                spec,
                args.out,
                jobs=args.jobs,
                scheduler=args.scheduler,
                resume=args.resume,
                progress=progress,
                packing=not args.no_packing,
                start_method="forkserver",  # one batch per process: the fork server cannot go stale
            )
    except (BatchError, CorruptResultsError) as exc:
        raise UserError(str(exc)) from None
    except KeyboardInterrupt:
        progress.close()
        print(
            f"cutin-acc batch: interrupted; every finished run is saved in {args.out}. "
            f"Continue with: {resume_command(args.spec, args.out)}",
            file=sys.stderr,
        )
        return 130
    finally:
        progress.close()
    if hasattr(spec, "runs"):  # a plug sweep: its events pooled into one validation
        return _pooled_plug_events(summary, args.json)
    if args.json:
        json.dump(_summary_json(summary), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(_summary_text(spec.name, summary))
    return 0


def _pooled_plug_events(summary, as_json: bool) -> int:
    """Write the plug batch's pooled ``events.parquet`` and ``validation.json`` into its folder."""
    from runner.batches.plug import pooled_events

    pooled = pooled_events(summary.out_dir)
    if len(pooled.events):
        pooled.events.to_parquet(summary.out_dir / "events.parquet", index=False)
    (summary.out_dir / "validation.json").write_text(json.dumps(pooled.validation, indent=1, default=str))
    counts = pooled.validation["counts"]
    line = {"runs_ok": summary.n_ok, "runs_failed": summary.n_failed, "skipped": summary.n_skipped, **counts}
    if as_json:
        json.dump(line, sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
    else:
        print(
            f"plug batch: {summary.n_ok} runs ok, {summary.n_failed} failed ({summary.n_skipped} done before); "
            f"{counts['events']} events ({counts.get('clean', 0)} clean, {counts.get('replay_modelled', 0)} "
            f"modelled by the replay) in {summary.out_dir / 'events.parquet'}, validation.json"
        )
    return 0


def _summary_json(summary) -> dict:
    from analysis.measures.batch_report import collision_probability, report_axes, run_counts

    results = summary.results
    axes = report_axes(results, summary.axes) if len(results) else []
    return {
        "out_dir": str(summary.out_dir),
        "n_runs": summary.n_runs,
        "n_skipped": summary.n_skipped,
        "n_ok": summary.n_ok,
        "n_failed": summary.n_failed,
        "wall_time_s": summary.wall_time_s,
        "runs_per_s": summary.runs_per_s,
        "totals": run_counts(results).to_dict(orient="records") if len(results) else [],
        "collision_probability": {
            axis: json.loads(collision_probability(results, [axis]).to_json(orient="records"))
            for axis in axes
        },
    }


def _summary_text(name: str, summary) -> str:
    from analysis.measures.batch_report import (
        collision_probability,
        format_probability_table,
        report_axes,
        run_counts,
    )

    results = summary.results
    lines = [
        f"batch {name!r}: {summary.n_ok + summary.n_failed} runs in {summary.wall_time_s:.1f} s "
        f"({summary.runs_per_s:.1f} runs/s): {summary.n_ok} ok, {summary.n_failed} failed"
        + (f"; {summary.n_skipped} were already done" if summary.n_skipped else ""),
    ]
    if not len(results):
        return "\n".join(lines)
    totals = run_counts(results)
    lines.append(
        f"results in {summary.out_dir} ({summary.n_runs} runs): "
        + ", ".join(f"{r.engine} {r.ok} ok / {r.failed} failed" for r in totals.itertuples())
    )
    overall = collision_probability(results, [])
    lines.append(
        "collision probability: "
        + ", ".join(f"{r.engine} {r.collision_probability:.3f}" for r in overall.itertuples())
    )
    for axis in report_axes(results, summary.axes):
        if results[axis].nunique() > _MAX_SUMMARY_VALUES:
            lines.append(f"(axis {axis}: {results[axis].nunique()} values; see cutin-acc report)")
            continue
        lines.append("")
        lines.append(f"collision probability by {axis}:")
        lines.append(format_probability_table(collision_probability(results, [axis]), axis))
    if summary.n_failed or int(totals["failed"].sum()):
        lines.append("")
        lines.append(f"failed runs and their errors: cutin-acc report {summary.out_dir} (failed_runs.csv)")
    return "\n".join(lines)
