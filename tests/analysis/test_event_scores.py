"""Validation scores (analysis.traffic.event_scores).

References: brute-force definitions written here (the AUC as the share of
positive-negative pairs ordered right, ties half; Spearman as Pearson's correlation of
average ranks; the confusion counted element by element).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import pytest

from analysis.traffic.event_scores import (
    confusion,
    error_summary,
    reliability_curve,
    roc_auc,
    roc_curve,
    spearman,
    validation_summary,
)
from analysis.traffic.events import FLAGS

RNG = np.random.default_rng(4)


def brute_auc(score, label):
    pos = [s for s, y in zip(score, label) if y]
    neg = [s for s, y in zip(score, label) if not y]
    wins = sum(1.0 if p > n else 0.5 if p == n else 0.0 for p, n in itertools.product(pos, neg))
    return wins / (len(pos) * len(neg))


@pytest.mark.parametrize("seed", range(5))
def test_auc_is_the_share_of_pairs_ordered_right(seed):
    rng = np.random.default_rng(seed)
    score = np.round(rng.random(60), 1)  # many ties
    label = rng.random(60) < 0.3
    assert roc_auc(score, label) == pytest.approx(brute_auc(score, label), abs=1e-12)
    fpr, tpr, _ = roc_curve(score, label)
    assert np.trapezoid(tpr, fpr) == pytest.approx(brute_auc(score, label), abs=1e-12)


def test_auc_with_one_class_is_undefined():
    assert math.isnan(roc_auc([0.1, 0.2], [True, True]))


def test_spearman_is_pearson_of_ranks():
    x, y = RNG.random(40), RNG.random(40)
    rx, ry = (pd.Series(v).rank().to_numpy() for v in (x, y))
    assert spearman(x, y) == pytest.approx(np.corrcoef(rx, ry)[0, 1], abs=1e-12)
    assert math.isnan(spearman([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]))


def test_confusion_counts_each_pair():
    p = RNG.random(50) < 0.5
    o = RNG.random(50) < 0.5
    c = confusion(p, o)
    assert (c["tp"], c["fp"], c["fn"], c["tn"]) == tuple(
        sum(1 for a, b in zip(p, o) if (a, b) == case) for case in ((1, 1), (1, 0), (0, 1), (0, 0))
    )


def test_error_summary_and_reliability():
    e = error_summary(np.arange(101) / 100.0 - 0.5)
    assert e["median"] == pytest.approx(0.25) and e["max"] == pytest.approx(0.5)
    r = reliability_curve([0.0, 0.15, 0.15, 1.0], [False, True, False, True], n_bins=10)
    assert r["events"][1] == 2 and r["observed"][1] == 0.5 and r["events"][9] == 1


def test_validation_summary_counts_clean_and_flagged():
    n = 6
    ev = pd.DataFrame(
        {
            **{f"flag_{f}": False for f in FLAGS},
            "clean": [True, True, True, False, False, False],
            "observed_min_gap": [1.0, 2.0, 3.0, 4.0, -1.0, 6.0],
            "replay_min_gap": [1.1, 2.0, 3.5, 4.0, -0.5, 6.0],
            "replay_min_gap_exact": [1.1, 2.0, 3.5, 4.0, -0.5, 6.0],
            "replayed": True,
            "replay_collision": [False, False, False, False, True, False],
            "observed_collision": [False, False, False, False, True, False],
            "observed_min_ttc": [np.inf, 1.0, 5.0, 9.0, 0.0, 3.0],
            "predicted": True,
            "predicted_collision": [False, True, False, False, True, False],
            "predicted_inverse_ttc": [0.0, 0.5, 0.0, 0.0, 1.0, 0.0],
            "predicted_collision_probability": [0.1, 0.6, 0.2, 0.0, 0.9, 0.3],
            "predicted_mean_inverse_ttc": [0.01, 0.4, 0.05, 0.0, 0.8, 0.1],
            "accepted_gap": np.linspace(5, 30, n),
            "cutin_relative_speed": np.zeros(n),
            "cutin_speed": np.full(n, 20.0),
            "cutin_state_source": "constant-speed",
        }
    )
    ev.loc[3:, "flag_road"] = True
    v = validation_summary(ev)
    assert v["counts"]["clean"] == 3 and v["counts"]["flags"]["road"] == 3
    assert v["replay"]["clean"]["min_gap_error_m"]["max"] == pytest.approx(0.5)
    assert v["replay"]["by_flag"]["road"]["min_gap_error_m"]["max"] == pytest.approx(0.5)
    pred = v["predictive"]["all"]
    assert pred["observed_conflicts"] == 2  # TTC 1.0 s and the collision
    assert pred["own_set_collision_vs_conflict"]["tp"] == 2
    assert pred["roc_auc_probability_vs_conflict"] == pytest.approx(1.0)
