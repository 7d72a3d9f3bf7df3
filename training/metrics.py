"""The three figures reported for every head and split, and the confusion matrix.

* window accuracy: the share of windows classified right (the paper's metric);
* class-balanced accuracy: the mean over classes of per-class recall, so that
  the long stirring demos do not outweigh the short pushing ones;
* demo accuracy: a sequence counts as right when the majority vote of its
  windows' predictions is its label (ties go to the smallest class index).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


def confusion_matrix(truth: np.ndarray, predicted: np.ndarray, num_classes: int) -> np.ndarray:
    """``[true class, predicted class]`` counts."""
    matrix = np.zeros((num_classes, num_classes), dtype=np.int64)
    np.add.at(matrix, (truth, predicted), 1)
    return matrix


def balanced_accuracy(truth: np.ndarray, predicted: np.ndarray, num_classes: int) -> float:
    """Mean recall over the classes present in ``truth``."""
    matrix = confusion_matrix(truth, predicted, num_classes)
    support = matrix.sum(axis=1)
    present = support > 0
    return float(np.mean(np.diag(matrix)[present] / support[present]))


def demo_votes(
    groups: np.ndarray, truth: np.ndarray, predicted: np.ndarray, num_classes: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per group (sequence): its label and the majority vote of its windows."""
    labels, votes = [], []
    for group in np.unique(groups):
        mask = groups == group
        labels.append(np.bincount(truth[mask], minlength=num_classes).argmax())
        votes.append(np.bincount(predicted[mask], minlength=num_classes).argmax())
    return np.array(labels), np.array(votes)


@dataclass(frozen=True)
class HeadMetrics:
    window: float
    balanced: float
    demo: float
    confusion: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {
            "window": self.window,
            "balanced": self.balanced,
            "demo": self.demo,
            "confusion": self.confusion.tolist(),
        }


def head_metrics(
    truth: np.ndarray, predicted: np.ndarray, groups: np.ndarray, num_classes: int
) -> HeadMetrics:
    demo_truth, demo_predicted = demo_votes(groups, truth, predicted, num_classes)
    return HeadMetrics(
        window=float(np.mean(truth == predicted)),
        balanced=balanced_accuracy(truth, predicted, num_classes),
        demo=float(np.mean(demo_truth == demo_predicted)),
        confusion=confusion_matrix(truth, predicted, num_classes),
    )
