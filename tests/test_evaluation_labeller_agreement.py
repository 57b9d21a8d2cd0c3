"""Labeller agreement metrics against brute-force references, and the comparison table on real files."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pcfgrasp.evaluation.labeller_agreement import (
    agreement_metrics,
    agreement_table,
    average_precision,
    compare_labellers,
    roc_auc,
)


def _auc_brute(score: np.ndarray, truth: np.ndarray) -> float:
    pos, neg = score[truth], score[~truth]
    wins = sum(1.0 if p > n else 0.5 if p == n else 0.0 for p, n in itertools.product(pos, neg))
    return wins / (len(pos) * len(neg))


def _ap_brute(score: np.ndarray, truth: np.ndarray) -> float:
    """Mean over positives of the precision among all grasps scoring at least that positive's score."""
    return float(np.mean([truth[score >= s].mean() for s in score[truth]]))


def test_auc_and_average_precision_match_brute_force() -> None:
    rng = np.random.default_rng(0)
    for ties in (False, True):
        score = rng.normal(size=60)
        if ties:
            score = np.round(score, 1)
        truth = rng.random(60) < 1 / (1 + np.exp(-2 * score))
        assert roc_auc(score, truth) == pytest.approx(_auc_brute(score, truth))
        assert average_precision(score, truth) == pytest.approx(_ap_brute(score, truth))
    truth = np.array([True, False, True, False])
    assert roc_auc(truth.astype(float), truth) == 1.0 and average_precision(truth.astype(float), truth) == 1.0
    assert np.isnan(roc_auc(np.ones(3), np.ones(3, bool)))  # one class only
    assert np.isnan(average_precision(np.ones(2), np.zeros(2, bool)))


def test_balanced_accuracy_and_counts() -> None:
    pred = np.array([1, 1, 1, 0, 0, 1], bool)
    truth = np.array([1, 1, 0, 0, 0, 0], bool)
    m = agreement_metrics(pred, truth)
    assert (m["tp"], m["fp"], m["fn"], m["tn"]) == (2, 2, 0, 2)
    assert m["balanced_accuracy"] == pytest.approx(0.5 * (1.0 + 0.5))
    assert m["accuracy"] == pytest.approx(4 / 6)
    # a binary labeller's AUC is its balanced accuracy
    assert roc_auc(pred.astype(float), truth) == pytest.approx(m["balanced_accuracy"])


def test_comparison_table_on_the_real_files(acronym_dir) -> None:
    files = sorted((acronym_dir / "examples" / "grasps").glob("*.h5"))
    rows = compare_labellers(files, labellers=("all", "pad_rays"), n=400, verbose=False)
    assert [r["labeller"] for r in rows] == ["all", "pad_rays"] * len(files)
    for everything, pads in zip(rows[::2], rows[1::2], strict=True):
        assert everything["balanced_accuracy"] == 0.5
        assert everything["accuracy"] == everything["true_positive_rate_truth"]
        assert pads["roc_auc"] > 0.75 and pads["grasps_per_cpu_second"] > 200
    table = agreement_table(rows)
    assert table.count("\n") == 2 + len(rows) and "| pad_rays |" in table
    with pytest.raises(ValueError, match=r"^labellers:"):
        compare_labellers(files, labellers=("flex",))
