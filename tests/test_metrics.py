"""Evaluation metrics on tiny hand-computed examples."""

import json

import numpy as np
import pytest

from training.metrics import (
    HeadMetrics,
    balanced_accuracy,
    confusion_matrix,
    demo_votes,
    head_metrics,
)


def _a(*values: int) -> np.ndarray:
    return np.array(values, dtype=np.int64)


def test_confusion_matrix_rows_are_truth_columns_predictions():
    matrix = confusion_matrix(_a(0, 0, 1, 2, 2, 2), _a(0, 1, 1, 2, 0, 2), 3)
    assert matrix.tolist() == [[1, 1, 0], [0, 1, 0], [1, 0, 2]]
    assert matrix.dtype == np.int64
    assert matrix.sum() == 6


def test_confusion_matrix_counts_repeats_and_keeps_unused_classes():
    matrix = confusion_matrix(_a(1, 1, 1), _a(3, 3, 1), 5)
    expected = np.zeros((5, 5), dtype=np.int64)
    expected[1, 3] = 2
    expected[1, 1] = 1
    np.testing.assert_array_equal(matrix, expected)


def test_balanced_accuracy_is_mean_recall():
    # Recalls: class 0 1/2, class 1 1/1, class 2 2/3.
    value = balanced_accuracy(_a(0, 0, 1, 2, 2, 2), _a(0, 1, 1, 2, 0, 2), 3)
    assert value == pytest.approx((1 / 2 + 1 + 2 / 3) / 3)


def test_balanced_accuracy_ignores_classes_absent_from_truth():
    # Class 2 never occurs; class 3 is only predicted. Recalls: class 0 1/2, class 1 1.
    value = balanced_accuracy(_a(0, 0, 1, 1), _a(0, 3, 1, 1), 4)
    assert value == pytest.approx(0.75)
    assert isinstance(value, float)


def test_balanced_accuracy_differs_from_window_accuracy_on_imbalance():
    truth = _a(0, 0, 0, 0, 0, 0, 0, 0, 0, 1)
    predicted = np.zeros(10, dtype=np.int64)
    assert np.mean(truth == predicted) == pytest.approx(0.9)
    assert balanced_accuracy(truth, predicted, 2) == pytest.approx(0.5)


def test_demo_votes_majority_per_group_in_group_order():
    groups = _a(5, 5, 5, 2, 2, 2)
    truth = _a(1, 1, 1, 0, 0, 0)
    predicted = _a(1, 0, 1, 2, 2, 0)
    labels, votes = demo_votes(groups, truth, predicted, 3)
    assert labels.tolist() == [0, 1]  # group 2 first, then group 5
    assert votes.tolist() == [2, 1]


def test_demo_vote_ties_go_to_smallest_class_index():
    groups = _a(0, 0, 0, 0, 1, 1, 1)
    truth = _a(3, 3, 3, 3, 2, 2, 2)
    predicted = _a(3, 1, 1, 3, 2, 0, 1)  # group 0: 1 and 3 tie; group 1: 0, 1, 2 tie
    labels, votes = demo_votes(groups, truth, predicted, 4)
    assert labels.tolist() == [3, 2]
    assert votes.tolist() == [1, 0]


def test_demo_votes_interleaved_groups():
    groups = _a(1, 0, 1, 0, 1)
    truth = _a(2, 0, 2, 0, 2)
    predicted = _a(2, 1, 2, 1, 0)
    labels, votes = demo_votes(groups, truth, predicted, 3)
    assert labels.tolist() == [0, 2]
    assert votes.tolist() == [1, 2]


def test_head_metrics_hand_computed():
    truth = _a(0, 0, 0, 1, 1, 2)
    predicted = _a(0, 1, 0, 1, 0, 2)
    groups = _a(0, 0, 0, 1, 1, 2)
    metrics = head_metrics(truth, predicted, groups, 3)
    assert isinstance(metrics, HeadMetrics)
    assert metrics.window == pytest.approx(4 / 6)
    assert metrics.balanced == pytest.approx((2 / 3 + 1 / 2 + 1) / 3)
    # Demo 0 votes 0 (right); demo 1 ties 0/1 and goes to 0 (wrong); demo 2 votes 2 (right).
    assert metrics.demo == pytest.approx(2 / 3)
    assert metrics.confusion.tolist() == [[2, 1, 0], [1, 1, 0], [0, 0, 1]]


def test_head_metrics_perfect_and_to_dict_is_json():
    truth = _a(0, 1, 1, 2)
    metrics = head_metrics(truth, truth.copy(), _a(0, 1, 1, 2), 3)
    assert (metrics.window, metrics.balanced, metrics.demo) == (1.0, 1.0, 1.0)
    data = json.loads(json.dumps(metrics.to_dict()))
    assert data == {
        "window": 1.0,
        "balanced": 1.0,
        "demo": 1.0,
        "confusion": [[1, 0, 0], [0, 2, 0], [0, 0, 1]],
    }
