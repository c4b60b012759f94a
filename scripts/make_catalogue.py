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


def _draw(rng: np.random.Generator, spec: tuple, size: int) -> np.ndarray:
    kind, centre, spread, low, high = spec
    out = np.empty(0)
    while out.size < size:
        z = rng.standard_normal(4 * size)
        x = centre * np.exp(spread * z) if kind == "log" else centre + spread * z
        out = np.concatenate([out, x[(x >= low) & (x <= high)]])
    return out[:size]


def make_catalogue(n_sets: int = N_SETS, seed: int = SEED) -> ParameterCatalogue:
    """Draw ``n_sets`` stable-without-delay sets; deterministic for ``seed``."""
    rng = np.random.default_rng(seed)
    kept: dict[str, list[np.ndarray]] = {c: [] for c in CATALOGUE_COLUMNS}
    count = 0
    while count < n_sets:
        batch = {c: _draw(rng, DISTRIBUTION[c], n_sets) for c in CATALOGUE_COLUMNS}
        stable = stable_without_delay(ParameterCatalogue(**batch))
        for c in CATALOGUE_COLUMNS:
            kept[c].append(batch[c][stable])
        count += int(stable.sum())
    return ParameterCatalogue(**{c: np.concatenate(kept[c])[:n_sets] for c in CATALOGUE_COLUMNS})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(__file__).resolve().parents[1] / "acc_controller" / "data" / "default_catalogue.csv"
    parser.add_argument("--out", type=Path, default=default)
    parser.add_argument("--n-sets", type=int, default=N_SETS)
    parser.add_argument("--seed", type=int, default=SEED)
    args = parser.parse_args()
    catalogue = make_catalogue(args.n_sets, args.seed)
    columns = catalogue.as_columns()
    lines = [",".join(CATALOGUE_COLUMNS)]
    for i in range(len(catalogue)):
        lines.append(",".join(f"{columns[c][i]:.6g}" for c in CATALOGUE_COLUMNS))
    args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {len(catalogue)} sets to {args.out}")


if __name__ == "__main__":
    main()
