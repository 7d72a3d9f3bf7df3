"""What a model answered on each demo, and every figure computed from it.

A model's run on a set of demos is reduced to :class:`DemoAnswers`, one per
demo: the class it gave at each of its evaluation steps (every keyframe for a
sequence model, every window for a windowed one) and its answer after each
observed fraction ``0.1 … 1.0`` of the demo, by the model's own rule. All the
figures of ``gnet cv`` and of ``metrics.json`` come from these, per head:

* ``window``: share of steps right (per window for a windowed model);
* ``window_balanced``: mean per-class recall over the steps;
* ``demo``: share of demos whose answer after the whole demo is right;
* ``demo_balanced``: mean per-class recall over those demo answers;
* ``early["f"]``: share of demos whose answer after a fraction ``f`` is right.

MANIAC demos show one action each, so each head's target is the demo's label.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from training.metrics import balanced_accuracy, confusion_matrix

HEADS = ("recognition", "prediction")
FRACTIONS = tuple(f"{0.1 * i:.1f}" for i in range(1, 11))
PERTURBATIONS = ("repeated", "spurious", "no_positions", "rescaled", "flicker", "missed")
"""The conditions beside the clean test demos that a unit may answer (issue 10)."""


def seen_after(fraction: float, num_keyframes: int) -> int:
    """Keyframes observed after ``fraction`` of a sequence (at least one)."""
    return max(1, math.ceil(fraction * num_keyframes - 1e-9))


@dataclass(frozen=True)
class DemoAnswers:
    name: str
    label: int
    num_keyframes: int
    steps: dict[str, list[int]]  # head -> class at each evaluation step
    answers: dict[str, dict[str, int]]  # fraction ("0.1" … "1.0") -> head -> class

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "label": self.label,
            "num_keyframes": self.num_keyframes,
            "steps": self.steps,
            "answers": self.answers,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DemoAnswers:
        return cls(**data)


def head_figures(demos: Sequence[DemoAnswers], head: str, num_classes: int) -> dict[str, Any]:
    """The five figures (fractions in [0, 1]) of one head over some demos."""
    step_truth = np.concatenate([np.full(len(d.steps[head]), d.label) for d in demos])
    step_pred = np.concatenate([np.asarray(d.steps[head], dtype=np.int64) for d in demos])
    truth = np.array([d.label for d in demos])
    final = np.array([d.answers["1.0"][head] for d in demos])
    return {
        "window": float(np.mean(step_truth == step_pred)),
        "window_balanced": balanced_accuracy(step_truth, step_pred, num_classes),
        "demo": float(np.mean(truth == final)),
        "demo_balanced": balanced_accuracy(truth, final, num_classes),
        "early": {
            f: float(np.mean(truth == np.array([d.answers[f][head] for d in demos])))
            for f in FRACTIONS
        },
    }


def extra_figures(demos: Sequence[DemoAnswers], num_classes: int) -> dict[str, dict[str, Any]]:
    """``window_balanced``, ``demo_balanced`` and ``early`` of every head the answers have."""
    keys = ("window_balanced", "demo_balanced", "early")
    return {
        head: {k: v for k, v in head_figures(demos, head, num_classes).items() if k in keys}
        for head in HEADS
        if demos and head in demos[0].steps
    }


def demo_confusion(demos: Sequence[DemoAnswers], head: str, num_classes: int) -> np.ndarray:
    truth = np.array([d.label for d in demos])
    return confusion_matrix(truth, np.array([d.answers["1.0"][head] for d in demos]), num_classes)


def sequence_answers(name: str, label: int, step_classes: dict[str, np.ndarray]) -> DemoAnswers:
    """A sequence model: a step per keyframe; the answer after ``f`` is the step's there."""
    num_keyframes = len(next(iter(step_classes.values())))
    return DemoAnswers(
        name=name,
        label=label,
        num_keyframes=num_keyframes,
        steps={h: [int(c) for c in v] for h, v in step_classes.items()},
        answers={
            f: {h: int(v[seen_after(float(f), num_keyframes) - 1]) for h, v in step_classes.items()}
            for f in FRACTIONS
        },
    )


def windowed_answers(
    name: str, label: int, newest_classes: dict[str, np.ndarray], window: int, num_classes: int
) -> DemoAnswers:
    """A windowed model, from its answer on the newest window at every keyframe.

    Its steps are its sliding windows (full windows, stride 1; the one short
    window of a demo of ≤ W keyframes). Its answer after ``s`` keyframes is the
    majority vote of the windows complete by then (ties to the smaller class
    index, as ``metrics.demo_votes``), or, before the first full window, its
    answer on the short window of what has been seen.
    """
    num_keyframes = len(next(iter(newest_classes.values())))
    first = min(window, num_keyframes) - 1  # keyframe that completes the first window
    steps = {h: [int(c) for c in v[first:]] for h, v in newest_classes.items()}
    answers: dict[str, dict[str, int]] = {}
    for f in FRACTIONS:
        seen = seen_after(float(f), num_keyframes)
        answers[f] = {}
        for head, classes in newest_classes.items():
            if seen - 1 < first:
                answers[f][head] = int(classes[seen - 1])
            else:
                votes = np.bincount(classes[first:seen], minlength=num_classes)
                answers[f][head] = int(votes.argmax())
    return DemoAnswers(name, label, num_keyframes, steps, answers)
