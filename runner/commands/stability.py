"""``cutin-acc stability``: stability of a parameter catalogue under a sensing delay."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from analysis.engine.outcome import finite_or_none
from runner.commands.common import print_json

__all__ = ["add_parser", "run"]

#: Delays (s) of the plotted curves: 0 to max(1.2 s, 2θ), this many points.
PLOT_POINTS = 31


def add_parser(subparsers) -> None:
    """Register ``stability``."""
    parser = subparsers.add_parser(
        "stability",
        help="stability and delay margin of every parameter set at a sensing delay",
        description=(
            "Decide for every controller parameter set whether the follower's delay equation "
            "x' = A x + BK x(t - θ) is asymptotically stable at the given delay, by the matrix "
            "Lambert W rule (rightmost eigenvalue of S_k over branches k = 0, ±1; residual of "
            "every branch checked) and/or by Chebyshev collocation of the infinitesimal "
            "generator refined by Newton (with a completeness bound). With --method both (the "
            "default) every set where the two differ is listed with the reason; each set's "
            "stable and rightmost_real are then the spectral method's (it carries a completeness "
            "bound) and its 'lambertw' and 'spectral' objects hold both. Also reports each set's "
            "delay margin (s): the largest delay up to which it stays stable. A set unstable "
            "without delay is an error (no delay margin)."
        ),
    )
    parser.add_argument("--delay", type=float, required=True, metavar="S", help="sensing delay θ (s), >= 0")
    parser.add_argument(
        "--params",
        metavar="CSV",
        default=None,
        help="parameter catalogue CSV (ks,kv,ka,lag,time_gap,standstill); default: the shipped catalogue",
    )
    parser.add_argument(
        "--method",
        choices=("lambertw", "spectral", "both"),
        default="both",
        help="lambertw, spectral, or both compared set by set (default)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--plot",
        metavar="PNG",
        default=None,
        help="save a figure: rightmost real part against delay, stable/unstable parameter "
        "sets at --delay, and the delay margins",
    )
    parser.set_defaults(func=run)


def _root(z) -> dict | None:
    z = complex(z)
    return {"re": z.real, "im": z.imag} if np.isfinite(z) else None


def run(args: argparse.Namespace) -> int:
    """Run ``stability``."""
    from acc_controller.validation import ParameterError, require_delay
    from analysis.spectrum.stability import (
        compare_at,
        delay_margin,
        require_stable_without_delay,
        stability_lambertw,
        stability_spectral,
    )
    from runner.commands.common import UserError
    from sumo_scenarios.files import load_catalogue

    plot = _plot_path(args.plot) if args.plot else None
    delay = require_delay(args.delay)
    catalogue = load_catalogue(args.params)
    source = args.params or "default catalogue"
    try:
        require_stable_without_delay(catalogue)
    except ParameterError as exc:
        raise UserError(f"{source}: {exc}") from None
    margin = delay_margin(catalogue)

    row = None
    sp = lw = None
    if args.method == "both":
        sp, lw, row = compare_at(catalogue, delay)
        main = sp
    elif args.method == "spectral":
        sp = main = stability_spectral(catalogue, delay)
    else:
        lw = main = stability_lambertw(catalogue, delay)

    verdict = main.verdicts()
    sp_verdict = sp.verdicts() if sp is not None else None
    lw_verdict = lw.verdicts() if lw is not None else None
    sets = []
    for i in range(len(catalogue)):
        entry = {
            "index": i,
            "stable": verdict[i],
            "rightmost_real": finite_or_none(main.rightmost_real[i]),
            "rightmost_root": _root(main.rightmost_root[i]),
            "delay_margin": finite_or_none(margin.margin[i]),
            "crossing_frequency": finite_or_none(margin.crossing_frequency[i]),
        }
        if sp is not None:
            entry["spectral"] = {
                "stable": sp_verdict[i],
                "rightmost_real": finite_or_none(sp.rightmost_real[i]),
                "n_right_half_plane": int(sp.n_right_half_plane[i]),
                "complete": bool(sp.complete[i]),
            }
        if lw is not None:
            entry["lambertw"] = {
                "stable": lw_verdict[i],
                "rightmost_real": finite_or_none(lw.rightmost_real[i]),
                "branch": lw.branch_of_rightmost[i],
                "max_residual": finite_or_none(lw.max_residual[i]),
                "complete": bool(lw.complete[i]),
                "note": lw.note[i],
            }
        if row is not None:
            entry["agree"] = bool(sp.decided[i] and lw.decided[i] and sp.stable[i] == lw.stable[i])
        sets.append(entry)

    out = {
        "delay": delay,
        "method": args.method,
        "params": source,
        "n_sets": len(catalogue),
        "n_stable": main.n_stable,
    }
    if row is not None:
        out.update(
            {
                "n_stable_spectral": row.n_stable_spectral,
                "n_stable_lambertw": row.n_stable_lambertw,
                "n_verdict_agree": row.n_verdict_agree,
                "n_root_agree": row.n_root_agree,
                "max_abscissa_difference": row.max_abscissa_difference,
                "max_lambertw_residual": row.max_residual,
                "disagreements": [d.to_json() for d in row.disagreements],
            }
        )
    elif lw is not None:
        out["max_lambertw_residual"] = (
            finite_or_none(np.nanmax(lw.max_residual)) if np.isfinite(lw.max_residual).any() else None
        )
        out["n_lambertw_incomplete"] = int((~lw.complete).sum())
    finite = margin.margin[np.isfinite(margin.margin)]
    out["delay_margin_min"] = finite_or_none(finite.min()) if finite.size else None
    out["delay_margin_median"] = finite_or_none(np.median(margin.margin))
    out["sets"] = sets

    if plot is not None:
        _plot(plot, catalogue, delay, main.stable, margin.margin)

    if args.json:
        print_json(out)
    else:
        print(_table(out, catalogue, row))
    return 0


def _verdict(stable: bool | None) -> str:
    """A set's verdict in the table: yes, NO, or ? (the method found no root)."""
    return "?" if stable is None else ("yes" if stable else "NO")


def _plot_path(path: str) -> Path:
    """``--plot``: a file, in an existing folder, of a format matplotlib writes; checked before any work."""
    from matplotlib.backend_bases import FigureCanvasBase

    from runner.commands.common import UserError

    plot = Path(path)
    formats = FigureCanvasBase.get_supported_filetypes()
    if plot.is_dir():
        raise UserError(f"--plot {path} is a folder; give a file such as {plot / 'stability.png'}")
    if plot.suffix[1:].lower() not in formats:
        raise UserError(
            f"--plot {path}: no figure format {plot.suffix or '(no extension)'}; "
            f"give one of .{', .'.join(sorted(formats))}"
        )
    if not plot.parent.is_dir():
        raise UserError(f"--plot {path}: no folder {plot.parent}")
    return plot


def _plot(path: Path, catalogue, delay, stable, margin) -> None:
    from analysis.figures.stability import stability_figure
    from analysis.spectrum.stability import rightmost_real_curve

    delays = np.linspace(0.0, max(1.2, 2.0 * delay), PLOT_POINTS)
    print(f"cutin-acc stability: spectral abscissa at {delays.size} delays for the plot...", file=sys.stderr)
    curves = rightmost_real_curve(catalogue, delays)
    fig = stability_figure(catalogue, delay, delays, curves, stable, margin)
    try:
        fig.savefig(path, dpi=120)
    except OSError as exc:
        from runner.commands.common import UserError

        raise UserError(f"cannot write plot {path}: {exc}") from None
    print(f"cutin-acc stability: figure written to {path}", file=sys.stderr)


def _fmt(x, spec=".4f") -> str:
    return "-" if x is None else format(x, spec)


def _table(out: dict, catalogue, row) -> str:
    lines = [
        f"stability at delay θ = {out['delay']:g} s over {out['n_sets']} parameter sets ({out['params']}), "
        f"method {out['method']}",
    ]
    if row is not None:
        lines.append(
            f"stable: {out['n_stable_spectral']} (spectral), {out['n_stable_lambertw']} (Lambert W); "
            f"verdicts agree on {row.n_verdict_agree}, rightmost roots on {row.n_root_agree} "
            f"(max |Δσ| {row.max_abscissa_difference:.1e} 1/s); max Lambert W residual {row.max_residual:.1e}"
        )
    else:
        undecided = sum(s["stable"] is None for s in out["sets"])
        lines.append(
            f"stable: {out['n_stable']} of {out['n_sets']}"
            + (f" ({undecided} undecided: no root found, see the notes)" if undecided else "")
        )
    lines.append(
        f"delay margin: min {_fmt(out['delay_margin_min'], '.3f')} s, median {_fmt(out['delay_margin_median'], '.3f')} s"
    )
    header = f"{'set':>4} {'ks':>7} {'kv':>7} {'ka':>7} {'lag':>6} {'tau':>6} {'stable':>6} {'rightmost':>10} {'margin':>7}"
    if row is not None or out["method"] == "lambertw":
        header += f" {'LW stable':>9} {'LW branch':>9} {'LW resid':>9}"
    lines += ["", header]
    for s in out["sets"]:
        i = s["index"]
        line = (
            f"{i:>4} {catalogue.ks[i]:>7.3f} {catalogue.kv[i]:>7.3f} {catalogue.ka[i]:>7.3f} "
            f"{catalogue.lag[i]:>6.3f} {catalogue.time_gap[i]:>6.3f} {_verdict(s['stable']):>6} "
            f"{_fmt(s['rightmost_real']):>10} {_fmt(s['delay_margin'], '.3f') if s['delay_margin'] is not None else 'inf':>7}"
        )
        if "lambertw" in s and (row is not None or out["method"] == "lambertw"):
            lw = s["lambertw"]
            branch = "-" if lw["branch"] is None else str(lw["branch"])
            resid = "-" if lw["max_residual"] is None else f"{lw['max_residual']:.1e}"
            line += f" {_verdict(lw['stable']):>9} {branch:>9} {resid:>9}"
        lines.append(line)
    if row is not None:
        lines.append("")
        if row.disagreements:
            lines.append(f"sets where the methods differ ({len(row.disagreements)}):")
            for d in row.disagreements:
                lines.append(f"  set {d.set_index} [{d.kind}]: {d.explanation}")
        else:
            lines.append("the two methods agree on every set")
    return "\n".join(lines)
