"""Generate the default controller parameter catalogue (acc_controller/data/default_catalogue.csv).

The source study aggregated its safety measures over 334 linear-controller
parameter sets calibrated to commercial ACC data; those sets are not public.
This script draws a stand-in from a documented, seeded joint distribution:

* centred (median) on the study's example set
  ks = 0.26 s⁻², kv = 0.71 s⁻¹, ka = -1.31, τ = 1.18 s, l0 = 7.64 m, T_L = 0.37 s;
* spreads from published calibrations: linear-controller fits to the OpenACC
  data report ks 0.05-0.15 s⁻², kv 0.03-0.61 s⁻¹ and τ 0.6-1.35 s; actuation
  lags in the literature range 0.2-0.6 s. The gains are positive and spread
  over a factor of several, so they are log-normal with σ_log = 0.5 (a factor
  1.65 per standard deviation), truncated to a range that contains both the
  example set and the OpenACC ranges;
* ka: no published spread for this parametrisation; assumed normal,
  sd 0.3, truncated to [-2.0, -0.5];
* τ: normal, sd 0.2 s, truncated to [0.6, 1.8] s (the OpenACC range, widened
  upwards to contain the example 1.18 s as the centre);
* l0: normal, sd 1.5 m, truncated to [2, 12] m (assumed);
* T_L: log-normal, σ_log = 0.3, truncated to the literature range [0.2, 0.6] s;
* independent draws (no published correlations); only sets asymptotically
  stable without delay are kept (Routh-Hurwitz), as all of the study's were.

Run ``python scripts/make_catalogue.py`` to regenerate; the output is
deterministic for the seed below.

**The fitted catalogue** (``acc_controller/data/fitted_catalogue.csv``,
``python scripts/make_catalogue.py --fitted``) is the same generator, seed and
centres with one number changed: the spread of the three gains ks, kv, ka
(their σ and their truncation range, measured in σ from the centre) is
multiplied by a factor fitted so that the share of sets stable at
θ = 0.3 s is the study's, 208 of 334 (ks and kv kept below twice the default's
upper bounds, :data:`GAIN_CEILING`) (:func:`fit_gain_spread`, by the exact
delay margin of :func:`analysis.spectrum.stability.delay_margin`). It fits one
published property of the study's population, never an output of the
experiments (no collision probability enters the fit). The gains are the
parameters whose spread is least known (ka's is assumed; ks and kv are
centred far from the OpenACC fits); τ, l0 and T_L keep their published or
physical ranges. The factor the fit finds (:data:`FITTED_GAIN_SPREAD`) is large:
the study's population is much closer to instability at θ = 0.3 s than a
population centred on its example set (delay margin 0.877 s) with moderate
spreads can be.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acc_controller.catalogue import (  # noqa: E402
    CATALOGUE_COLUMNS,
    ParameterCatalogue,
    stable_without_delay,
)
from analysis.spectrum.stability import delay_margin  # noqa: E402

SEED = 20261213
N_SETS = 334

#: (kind, centre, spread, low, high) per column; "log" spreads are σ of ln(x).
DISTRIBUTION = {
    "ks": ("log", 0.26, 0.5, 0.05, 0.60),
    "kv": ("log", 0.71, 0.5, 0.03, 1.50),
    "ka": ("normal", -1.31, 0.3, -2.0, -0.5),
    "lag": ("log", 0.37, 0.3, 0.20, 0.60),
    "time_gap": ("normal", 1.18, 0.2, 0.60, 1.80),
    "standstill": ("normal", 7.64, 1.5, 2.0, 12.0),
}


#: The columns whose spread the fitted catalogue widens (the controller gains).
GAINS = ("ks", "kv", "ka")

#: With a gain spread above 1, ks and kv stay below this multiple of the default's upper bounds
#: (1.2 s⁻², 3.0 s⁻¹): beyond it the linear law demands more than the braking bound for a metre or
#: a metre per second of error, and such sets blow up before the cut-in (measured: with the
#: ceiling off, the fit reaches kv = 19 s⁻¹ and the exact engine needs its event solver for them).
GAIN_CEILING = 2.0

#: The study's share of sets stable at its headline delay: 208 of 334 at θ = 0.3 s.
STUDY_STABLE = (208, 334, 0.3)

#: The gain-spread factor :func:`fit_gain_spread` finds for the seed above (the fitted catalogue).
FITTED_GAIN_SPREAD = 8.16

#: The factors the fit scans (step 0.01).
FIT_GRID = tuple(round(1.0 + 0.01 * k, 2) for k in range(1501))


def distribution(gain_spread: float = 1.0) -> dict[str, tuple]:
    """:data:`DISTRIBUTION` with the gains' σ and truncation range (in σ from the centre) times ``gain_spread``.

    The upper bounds of ks and kv are then at most :data:`GAIN_CEILING` times the default's.
    """
    if not gain_spread >= 1.0:
        raise ValueError(f"gain_spread must be >= 1, got {gain_spread!r}")
    if gain_spread == 1.0:
        return dict(DISTRIBUTION)
    out = dict(DISTRIBUTION)
    for column in GAINS:
        kind, centre, spread, low, high = DISTRIBUTION[column]
        if kind == "log":
            ceiling = GAIN_CEILING * high
            low, high = centre * (low / centre) ** gain_spread, centre * (high / centre) ** gain_spread
            high = min(high, ceiling)
        else:
            low, high = centre + (low - centre) * gain_spread, centre + (high - centre) * gain_spread
        out[column] = (kind, centre, spread * gain_spread, low, high)
    return out


def _draw(rng: np.random.Generator, spec: tuple, size: int) -> np.ndarray:
    kind, centre, spread, low, high = spec
    out = np.empty(0)
    while out.size < size:
        z = rng.standard_normal(4 * size)
        x = centre * np.exp(spread * z) if kind == "log" else centre + spread * z
        out = np.concatenate([out, x[(x >= low) & (x <= high)]])
    return out[:size]


def make_catalogue(n_sets: int = N_SETS, seed: int = SEED, gain_spread: float = 1.0) -> ParameterCatalogue:
    """Draw ``n_sets`` stable-without-delay sets; deterministic for ``seed`` and ``gain_spread``."""
    rng = np.random.default_rng(seed)
    spec = distribution(gain_spread)
    kept: dict[str, list[np.ndarray]] = {c: [] for c in CATALOGUE_COLUMNS}
    count = 0
    while count < n_sets:
        batch = {c: _draw(rng, spec[c], n_sets) for c in CATALOGUE_COLUMNS}
        stable = stable_without_delay(ParameterCatalogue(**batch))
        for c in CATALOGUE_COLUMNS:
            kept[c].append(batch[c][stable])
        count += int(stable.sum())
    return ParameterCatalogue(**{c: np.concatenate(kept[c])[:n_sets] for c in CATALOGUE_COLUMNS})


def stable_count(catalogue: ParameterCatalogue, delay: float) -> int:
    """Sets whose delay margin exceeds ``delay`` (stable for every delay up to it)."""
    return int(np.sum(delay_margin(catalogue).margin > delay))


def fit_gain_spread(
    n_sets: int = N_SETS, seed: int = SEED, target: tuple[int, int, float] = STUDY_STABLE
) -> tuple[float, int]:
    """The smallest factor of :data:`FIT_GRID` whose catalogue is nearest the target's stable share.

    ``target`` is (stable, of, delay θ in s); the count is rescaled to ``n_sets``.
    Returns the factor and the number of stable sets it gives.
    """
    stable, of, delay = target
    want = stable * n_sets / of
    best = (np.inf, 1.0, 0)
    for factor in FIT_GRID:
        count = stable_count(make_catalogue(n_sets, seed, factor), delay)
        if abs(count - want) < best[0]:
            best = (abs(count - want), factor, count)
        if best[0] < 0.5:
            break
    return best[1], best[2]


def catalogue_csv(catalogue: ParameterCatalogue) -> str:
    """The CSV text of ``catalogue`` (6 significant digits, header :data:`CATALOGUE_COLUMNS`)."""
    columns = catalogue.as_columns()
    lines = [",".join(CATALOGUE_COLUMNS)]
    for i in range(len(catalogue)):
        lines.append(",".join(f"{columns[c][i]:.6g}" for c in CATALOGUE_COLUMNS))
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    data = Path(__file__).resolve().parents[1] / "acc_controller" / "data"
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--n-sets", type=int, default=N_SETS)
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument(
        "--fitted",
        action="store_true",
        help="the fitted catalogue: gains' spread fitted to the study's 208/334 stable at θ = 0.3 s",
    )
    parser.add_argument(
        "--refit", action="store_true", help="with --fitted: rerun the fit (prints the factor)"
    )
    args = parser.parse_args()
    factor = 1.0
    if args.fitted:
        factor = FITTED_GAIN_SPREAD
        if args.refit:
            factor, count = fit_gain_spread(args.n_sets, args.seed)
            print(f"fitted gain spread factor {factor:g}: {count} of {args.n_sets} stable at θ = 0.3 s")
    out = args.out or data / ("fitted_catalogue.csv" if args.fitted else "default_catalogue.csv")
    catalogue = make_catalogue(args.n_sets, args.seed, factor)
    out.write_text(catalogue_csv(catalogue), encoding="utf-8")
    print(f"wrote {len(catalogue)} sets to {out} (gain spread factor {factor:g})")


if __name__ == "__main__":
    main()
