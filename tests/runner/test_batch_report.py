"""Batch report tables and figures on a hand-made results table (counts checked by hand)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from analysis.measures.batch_report import (
    collision_probability,
    curve_figure,
    engine_agreement,
    heatmap_figure,
    inverse_ttc,
    inverse_ttc_cdf_figure,
    report_axes,
    report_contents,
    run_counts,
)


@pytest.fixture
def results() -> pd.DataFrame:
    """Two delays x two anticipations x two parameter sets, both engines; one failed SUMO run."""
    rows = []
    for engine in ("analytic", "sumo"):
        for delay in (0.0, 0.3):
            for anticipation in (0.0, 1.0):
                for param_set in (0, 1):
                    # A collision when the delay is 0.3 without anticipation; TTC 2 s (set 0) or 4 s (set 1).
                    collision = delay == 0.3 and anticipation == 0.0
                    rows.append(
                        {
                            "key": f"{engine}-{delay}-{anticipation}-{param_set}",
                            "case_key": f"{delay}-{anticipation}-{param_set}",
                            "engine": engine,
                            "sensing.delay": delay,
                            "sensing.anticipation": anticipation,
                            "param_set": param_set,
                            "collision": collision,
                            "ttc": (2.0 if param_set == 0 else 4.0) if collision else None,
                            "min_gap": -1.0 if collision else 3.0 + param_set,
                            "status": "ok",
                        }
                    )
    frame = pd.DataFrame(rows).astype({"collision": "boolean"})
    failed = (frame["engine"] == "sumo") & (frame["sensing.delay"] == 0.0) & (frame["param_set"] == 1)
    failed &= frame["sensing.anticipation"] == 1.0
    frame.loc[failed, ["status", "collision", "ttc", "min_gap"]] = ["failed", None, None, None]
    return frame


def test_collision_probability_counts_ok_runs_per_value(results):
    table = collision_probability(results, ["sensing.delay"]).set_index(["engine", "sensing.delay"])
    # By hand: delay 0.3 has 4 runs per engine, the 2 without anticipation collide.
    assert table.loc[("analytic", 0.3), ["n_runs", "n_collisions"]].tolist() == [4, 2]
    assert table.loc[("analytic", 0.3), "collision_probability"] == 0.5
    # E[1/t*] = (1/2 + 1/4 + 0 + 0) / 4.
    assert table.loc[("analytic", 0.3), "mean_inverse_ttc"] == pytest.approx(0.1875, rel=1e-15)
    # The failed SUMO run is counted apart, not as a run without collision.
    assert table.loc[("sumo", 0.0), ["n_runs", "n_failed", "n_collisions"]].tolist() == [3, 1, 0]


def test_overall_and_counts(results):
    overall = collision_probability(results, []).set_index("engine")
    assert overall.loc["analytic", "collision_probability"] == 2 / 8
    assert overall.loc["sumo", "collision_probability"] == 2 / 7
    counts = run_counts(results).set_index("engine")
    assert counts.loc["sumo"].tolist() == [7, 1, 8]


def test_inverse_ttc_is_zero_without_collision_and_nan_when_failed(results):
    values = inverse_ttc(results)
    assert sorted(values.dropna().unique()) == [0.0, 0.25, 0.5]
    assert values[results["status"] == "failed"].isna().all()


def test_a_collision_at_the_cutin_instant_has_infinite_inverse_ttc(results):
    """t* = 0 gives 1/t* = inf (as analysis.measures.stochastic.inverse_ttc), not 0: the worst case is no safe run."""
    frame = results.copy()
    hit = frame.index[frame["collision"].fillna(False).astype(bool)][0]
    frame.loc[hit, "ttc"] = 0.0
    assert inverse_ttc(frame)[hit] == np.inf
    table = collision_probability(frame, ["sensing.delay"])
    row = table[(table.engine == frame.loc[hit, "engine"]) & (table["sensing.delay"] == 0.3)].iloc[0]
    assert row["mean_inverse_ttc"] == np.inf
    # The CDF stays below 1 by the share of infinite values (1 of the engine's 8 runs).
    figure = inverse_ttc_cdf_figure(frame)
    ys = figure.axes[0].get_lines()[0].get_ydata()
    assert np.all(np.isfinite(figure.axes[0].get_xlim())) and ys[-1] == pytest.approx(7 / 8)


def test_engine_agreement_pairs_cases(results):
    agreement = engine_agreement(results).iloc[0]
    # 7 cases have both engines ok (one SUMO run failed); the toy engines agree on all.
    assert agreement["n_cases"] == 7 and agreement["collision_agreement"] == 1.0
    assert agreement["max_abs_min_gap_difference"] == 0.0


def test_heatmap_shows_the_probability_grid(results):
    figure = heatmap_figure(results, "sensing.delay", "sensing.anticipation")
    assert isinstance(figure, Figure)
    analytic_panel = figure.axes[0]
    grid = np.asarray(analytic_panel.images[0].get_array())
    # Rows: anticipation 0, 1; columns: delay 0, 0.3. Only (delay 0.3, no anticipation) collides.
    np.testing.assert_array_equal(grid, [[0.0, 1.0], [0.0, 0.0]])
    assert [t.get_text() for t in analytic_panel.get_xticklabels()] == ["0", "0.3"]


def test_curves_have_a_line_per_engine_and_group(results):
    figure = curve_figure(results, "sensing.delay", "sensing.anticipation")
    lines = figure.axes[0].get_lines()
    assert len(lines) == 4  # 2 engines x 2 anticipations
    ys = {line.get_label(): list(line.get_ydata()) for line in lines}
    assert ys["analytic, sensing.anticipation = 0"] == [0.0, 1.0]


def test_inverse_ttc_cdf_steps_to_one(results):
    figure = inverse_ttc_cdf_figure(results)
    line = figure.axes[0].get_lines()[0]  # analytic: 8 runs, 1/t* = 0 (6 runs), 0.25, 0.5
    ys = line.get_ydata()
    assert ys[0] == pytest.approx(6 / 8) and ys[-1] == 1.0


def test_report_contents_names(results):
    axes = report_axes(results, ["sensing.delay", "sensing.anticipation", "param_set"])
    assert axes == ["sensing.delay", "sensing.anticipation"]  # parameter sets are pooled
    tables, figures = report_contents(results, axes)
    assert {"runs", "collision_by_sensing-delay", "engine_agreement", "failed_runs"} <= set(tables)
    assert {"heatmap_sensing-delay_sensing-anticipation", "curve_sensing-delay", "inverse_ttc_cdf"} <= set(
        figures
    )
    assert len(tables["failed_runs"]) == 1
