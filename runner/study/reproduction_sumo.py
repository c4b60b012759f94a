"""The study's headline cells in SUMO, through the batch runner, beside the exact engine.

Two sweeps per catalogue (``cutin-acc batch`` files written into the results
folder, run by :func:`runner.batches.driver.run_batch` with both engines so that every
SUMO run is paired with the exact run of the same case):

* **corners**: the §3.3 grids' corners — the original leader at
  (Δs_l, Δv_l) ∈ {0, 5}² with the cut-in at Δs_c = Δv_c = -5 (the cut-in grid's
  corner is the leader grid's (5, 5)) — at θ ∈ {0, 0.3} × φ ∈ {0, 0.3, 0.6};
* **slice**: one §3.4 slice — Δs_c = -10 with the dip at θ = 0.3 s over
  φ = 0…1.3 s (step 0.1; 1.3 s is the largest that acts from t = -1 s).

Both with max-braking at u_b = -5 m/s² and prediction accuracy 1 (every cut-in
predicted, so that a SUMO run and its exact twin are the same case).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["SWEEPS", "sweep_text", "run_sumo_cells", "agreement_table"]

#: name -> (axes TOML lines, base overrides TOML lines)
SWEEPS: dict[str, tuple[str, str]] = {
    "corners": (
        '"leader.spacing_deviation" = [0.0, 5.0]\n'
        '"leader.speed_difference" = [0.0, 5.0]\n'
        '"sensing.delay" = [0.0, 0.3]\n'
        '"sensing.anticipation" = [0.0, 0.3, 0.6]\n',
        "",
    ),
    "slice": (
        '"sensing.anticipation" = { start = 0.0, stop = 1.3, step = 0.1 }\n',
        '"cutin.spacing_deviation" = -10.0\n"sensing.delay" = 0.3\n',
    ),
}

#: The inputs that identify a cell (the swept keys).
CELL_KEYS = (
    "leader.spacing_deviation",
    "leader.speed_difference",
    "sensing.delay",
    "sensing.anticipation",
)


def sweep_text(name: str, catalogue_csv: Path, max_braking: float = -5.0) -> str:
    """The sweep file of :data:`SWEEPS` ``name`` over the catalogue in ``catalogue_csv``."""
    axes, overrides = SWEEPS[name]
    return (
        f'name = "reproduce-{name}"\n'
        'engines = ["analytic", "sumo"]\n'
        "[base]\n"
        'scenario = "aggressive"\n'
        "[base.set]\n"
        '"response.mode" = "max-braking"\n'
        f'"response.max_braking" = {max_braking!r}\n'
        '"sensing.prediction_accuracy" = 1.0\n'
        f"{overrides}"
        "[axes]\n"
        f"{axes}"
        f'catalogue = {{ source = "{catalogue_csv.as_posix()}" }}\n'
    )


def run_sumo_cells(folder: Path, catalogue_csv: Path, jobs: int | None = None) -> dict[str, pd.DataFrame]:
    """Run both sweeps into ``folder/NAME`` and return their results tables (one row per run)."""
    from runner.batches.driver import run_batch
    from sumo_scenarios.sweep import parse_sweep

    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for name in SWEEPS:
        spec_path = folder / f"{name}.toml"
        spec_path.write_text(sweep_text(name, catalogue_csv.resolve()), encoding="utf-8")
        spec = parse_sweep(spec_path.read_text(encoding="utf-8"), spec_path)
        out[name] = run_batch(spec, folder / name, jobs=jobs, start_method="forkserver").results
    return out


def agreement_table(results: pd.DataFrame) -> pd.DataFrame:
    """Per cell: collision probability by SUMO and by the exact engine, and how often the verdicts agree.

    Returns
    -------
    pandas.DataFrame
        One row per cell (the swept inputs present): ``n_sets``, ``p_sumo``, ``p_analytic``,
        ``p_difference``, ``verdict_agreement`` (share of sets whose collision verdict is the
        same in both engines, over the sets that ran in both), ``max_min_gap_difference_m``,
        ``n_failed`` (runs of the cell that failed, either engine).
    """
    keys = [k for k in CELL_KEYS if k in results.columns]
    ok = results[results.status == "ok"]
    wide = ok.pivot_table(
        index=["case_key", "param_set", *keys],
        columns="engine",
        values=["collision", "min_gap"],
        aggfunc="first",
    )
    wide.columns = [f"{a}_{b}" for a, b in wide.columns]
    wide = wide.reset_index()
    failed = results[results.status != "ok"].groupby(keys).size()
    rows = []
    for cell, part in wide.groupby(keys, sort=True):
        cell = cell if isinstance(cell, tuple) else (cell,)
        sumo, exact = part.collision_sumo.astype(bool), part.collision_analytic.astype(bool)
        rows.append(
            {
                **dict(zip(keys, cell)),
                "n_sets": len(part),
                "p_sumo": float(sumo.mean()),
                "p_analytic": float(exact.mean()),
                "p_difference": float(sumo.mean() - exact.mean()),
                "verdict_agreement": float(np.mean(sumo.to_numpy() == exact.to_numpy())),
                "max_min_gap_difference_m": float(np.max(np.abs(part.min_gap_sumo - part.min_gap_analytic))),
                "n_failed": int(failed.get(cell if len(keys) > 1 else cell[0], 0)),
            }
        )
    return pd.DataFrame(rows)
