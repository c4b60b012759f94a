"""Benchmark: stability of 1,000 parameter sets at one delay by both methods.

The 1,000 sets are drawn from the distribution of the shipped catalogue
(``scripts/make_catalogue.py``, another seed), all stable without delay. At
θ = 0.3 s each method decides every set:

* spectral: rank-one Chebyshev collocation + Newton on the quasi-polynomial
  (:func:`analysis.spectrum.stability.stability_spectral`), target <= 2 s;
* Lambert W: ``S_k`` for k = 0, ±1 with Newton on ``q = KQ`` and the residual
  ``‖S - A - BK e^{-Sθ}‖`` checked (:func:`analysis.spectrum.stability.stability_lambertw`),
  target: every residual <= 1e-10.

Each method is timed ``--repeat`` times (best reported; the machine is
shared). Run: ``python benchmarks/stability.py [--sets 1000] [--delay 0.3] [--repeat 3]``.

``--tables`` also prints the tables of docs/stability.md: the agreement of the two
methods on the shipped catalogue (θ = 0..0.3 s, then longer delays with and
without the delay continuation), and the series' spacing error against the
exact engine as a function of the number of roots.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from acc_controller.parameters import SensingParams  # noqa: E402
from analysis.engine.exact import solve  # noqa: E402
from analysis.spectrum.series import series_solution  # noqa: E402
from analysis.spectrum.stability import AGREEMENT_DELAYS, compare_at, stability_lambertw, stability_spectral  # noqa: E402
from sumo_scenarios.files import load_catalogue, load_scenario  # noqa: E402

_spec = importlib.util.spec_from_file_location("make_catalogue", ROOT / "scripts" / "make_catalogue.py")
_make = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_make)

#: Seed of the benchmark sets (the shipped catalogue uses make_catalogue.SEED).
SEED = 20261214


def _best(fn, repeat):
    times, result = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return min(times), result


def agreement_tables() -> None:
    """The two methods on the shipped catalogue."""
    catalogue = load_catalogue()
    print(
        "\n| θ (s) | stable (spectral) | stable (Lambert W) | verdicts agree | rightmost roots agree "
        "| max abs Δσ (1/s) | max residual | S_0 / S_1 / S_-1 hold the rightmost root | listed |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for delay in AGREEMENT_DELAYS:
        sp, lw, row = compare_at(catalogue, delay)
        root = sp.rightmost_root[:, None]
        holds = [
            int(
                ((np.abs(s.eigenvalues - root) < 1e-8) | (np.abs(s.eigenvalues - np.conj(root)) < 1e-8))
                .any(axis=1)
                .sum()
            )
            for s in lw.solutions
        ]
        print(
            f"| {delay:.2f} | {row.n_stable_spectral} | {row.n_stable_lambertw} | {row.n_verdict_agree} "
            f"| {row.n_root_agree} | {row.max_abscissa_difference:.1e} | {row.max_residual:.1e} "
            f"| {' / '.join(map(str, holds))} | {len(row.disagreements)} |"
        )
    print("\nlonger delays (continuation 64 steps | none):")
    for delay in (0.5, 1.0, 1.5, 2.0, 3.0):
        for steps in (64, 0):
            _, _, row = compare_at(catalogue, delay, continuation_steps=steps)
            print(
                f"  θ = {delay:g} s, continuation {steps:>2}: {row.n_stable_spectral} stable, "
                f"verdicts agree {row.n_verdict_agree}, roots agree {row.n_root_agree}, listed "
                f"{[(d.set_index, d.kind) for d in row.disagreements]}"
            )
            for d in row.disagreements:
                print(f"      set {d.set_index}: {d.explanation}")


def series_table() -> None:
    """Max spacing error (m) of the series against analysis.engine.exact."""
    cases = [("table1", 0.3, 0.0), ("aggressive", 0.3, 0.0), ("aggressive", 0.3, 0.2), ("table1", 0.1, 0.0)]
    print("\nmax |spacing error| (m) for t >= θ  [and for t >= t_start + θ]")
    print("| roots | " + " | ".join(f"{n} θ={d:g} φ={p:g}" for n, d, p in cases) + " |")
    print("|---" * (len(cases) + 1) + "|")
    rows: dict[int, list[str]] = {}
    for name, delay, phi in cases:
        from dataclasses import replace

        scenario = replace(load_scenario(name), sensing=SensingParams(delay=delay, anticipation=phi))
        t = np.linspace(scenario.time.start, scenario.time.end, 1201)
        exact = solve(scenario, t)
        ref = exact.cutin_position - exact.follower_position
        for n in (2, 4, 6, 10, 20, 40):
            sol = series_solution(scenario, t, n)
            err = np.abs(sol.spacing - ref)
            rows.setdefault(sol.n_terms, []).append(
                f"{err[t >= delay].max():.1e} [{err[t >= scenario.time.start + delay].max():.1e}]"
            )
    for n, cells in rows.items():
        print(f"| {n} | " + " | ".join(cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=1000)
    parser.add_argument("--delay", type=float, default=0.3)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument(
        "--tables",
        action="store_true",
        help="also print the agreement and series tables of docs/stability.md",
    )
    args = parser.parse_args()
    catalogue = _make.make_catalogue(args.sets, SEED)

    t_sp, sp = _best(lambda: stability_spectral(catalogue, args.delay), args.repeat)
    t_lw, lw = _best(lambda: stability_lambertw(catalogue, args.delay), args.repeat)

    residuals = np.concatenate([s.residual[s.success] for s in lw.solutions])
    agree = int((sp.stable == lw.stable).sum())
    same_root = int(
        np.sum(np.abs(sp.rightmost_real - lw.rightmost_real) <= 1e-8 * (1 + np.abs(sp.rightmost_real)))
    )
    print(f"{len(catalogue)} parameter sets at θ = {args.delay:g} s (best of {args.repeat})")
    print(f"{'method':<28}{'time (s)':>10}{'target':>14}")
    print(f"{'spectral (collocation)':<28}{t_sp:>10.3f}{'<= 2 s':>14}")
    print(f"{'Lambert W (k = 0, ±1)':<28}{t_lw:>10.3f}{'-':>14}")
    print(f"ratio Lambert W / spectral: {t_lw / t_sp:.1f}")
    print(
        f"Lambert W residual: max {residuals.max():.1e}, median {np.median(residuals):.1e} "
        f"(target <= 1e-10); branch solves failed: "
        f"{sum(int((~s.success).sum()) for s in lw.solutions)} of {len(lw.solutions) * len(catalogue)}"
    )
    print(f"spectral completeness bound met: {int(sp.complete.sum())} of {len(catalogue)}")
    print(
        f"stable: {sp.n_stable} (spectral), {lw.n_stable} (Lambert W); verdicts agree {agree}, rightmost roots agree {same_root}"
    )
    if args.tables:
        agreement_tables()
        series_table()


if __name__ == "__main__":
    main()
