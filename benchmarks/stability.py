"""Benchmark: stability of 1,000 parameter sets at one delay by both methods.

The 1,000 sets are drawn from the distribution of the shipped catalogue
(``scripts/make_catalogue.py``, another seed), all stable without delay. At
θ = 0.3 s each method decides every set:

* spectral: rank-one Chebyshev collocation + Newton on the quasi-polynomial
  (:func:`analysis.stability.stability_spectral`), target <= 2 s;
* Lambert W: ``S_k`` for k = 0, ±1 with Newton on ``q = KQ`` and the residual
  ``‖S - A - BK e^{-Sθ}‖`` checked (:func:`analysis.stability.stability_lambertw`),
  target: every residual <= 1e-10.

Each method is timed ``--repeat`` times (best reported; the machine is
shared). Run: ``python benchmarks/stability.py [--sets 1000] [--delay 0.3] [--repeat 3]``.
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

from analysis.stability import stability_lambertw, stability_spectral  # noqa: E402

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=1000)
    parser.add_argument("--delay", type=float, default=0.3)
    parser.add_argument("--repeat", type=int, default=3)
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


if __name__ == "__main__":
    main()
