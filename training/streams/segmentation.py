"""Scoring answers on streams as the action-segmentation literature does (MS-TCN, ASFormer).

Per stream, ``truth[t]`` is the action of keyframe ``t`` and ``answer[t]`` the
model's answer right after it. Over the streams of one unit:

* ``keyframe``: share of keyframes answered right; ``keyframe_balanced``: the
  mean per-class recall over keyframes;
* ``edit``: the segmental edit score, ``1 - levenshtein(P, G) / max(|P|, |G|)``
  over the segment label sequences, the mean over streams (Lea et al. 2016);
* ``f1@10``, ``f1@25``, ``f1@50``: a predicted segment is a hit when its IoU
  with a true segment of the same action, not hit before, reaches the threshold
  (the best-IoU one); F1 from hits, misses and false alarms summed over streams
  (MS-TCN's ``f_score``);
* ``segment_end``: share of true segments whose answer at their last keyframe
  is right;
* ``delay``: the median, over every boundary (each true segment but a stream's
  first), of the keyframes from the boundary until the answer is the new action
  and stays it to the segment's end; a segment never settled counts its length;
  ``settled`` is the share of boundaries that did settle.

The prediction head is scored against the action ``horizon`` keyframes ahead;
``next_action`` is its share right, at the last ``horizon`` keyframes before
each boundary, on the next segment's action.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from training.metrics import balanced_accuracy

OVERLAPS = (0.10, 0.25, 0.50)
FIGURES = (
    "keyframe",
    "keyframe_balanced",
    "edit",
    *(f"f1@{round(100 * o)}" for o in OVERLAPS),
    "segment_end",
    "settled",
)


def segments_of(labels: np.ndarray) -> list[tuple[int, int, int]]:
    """``(label, start, end)`` of each run of one label (end exclusive)."""
    labels = np.asarray(labels)
    if not len(labels):
        return []
    edges = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(labels)]])
    return [(int(labels[s]), int(s), int(e)) for s, e in zip(starts, ends, strict=True)]


def edit_score(answer: np.ndarray, truth: np.ndarray) -> float:
    p = [s[0] for s in segments_of(answer)]
    g = [s[0] for s in segments_of(truth)]
    distance = np.zeros((len(p) + 1, len(g) + 1))
    distance[:, 0] = np.arange(len(p) + 1)
    distance[0, :] = np.arange(len(g) + 1)
    for i in range(1, len(p) + 1):
        for j in range(1, len(g) + 1):
            distance[i, j] = min(
                distance[i - 1, j] + 1,
                distance[i, j - 1] + 1,
                distance[i - 1, j - 1] + (p[i - 1] != g[j - 1]),
            )
    return 1.0 - float(distance[-1, -1]) / max(len(p), len(g), 1)


def overlap_counts(answer: np.ndarray, truth: np.ndarray, overlap: float) -> tuple[int, int, int]:
    """(hits, false alarms, misses) at one IoU threshold."""
    predicted, true = segments_of(answer), segments_of(truth)
    used = [False] * len(true)
    hits = false_alarms = 0
    for label, start, end in predicted:
        best, best_iou = -1, 0.0
        for j, (t_label, t_start, t_end) in enumerate(true):
            if t_label != label:
                continue
            inter = min(end, t_end) - max(start, t_start)
            union = max(end, t_end) - min(start, t_start)
            iou = max(inter, 0) / union
            if iou > best_iou:
                best, best_iou = j, iou
        if best >= 0 and best_iou >= overlap and not used[best]:
            used[best] = True
            hits += 1
        else:
            false_alarms += 1
    return hits, false_alarms, len(true) - sum(used)


def boundary_delays(answer: np.ndarray, truth: np.ndarray) -> list[tuple[int, bool]]:
    """(delay, settled) of every true segment after a stream's first."""
    out = []
    for label, start, end in segments_of(truth)[1:]:
        wrong = np.flatnonzero(answer[start:end] != label)
        if not len(wrong):
            out.append((0, True))
        elif wrong[-1] == end - start - 1:
            out.append((end - start, False))
        else:
            out.append((int(wrong[-1]) + 1, True))
    return out


def ahead(truth: np.ndarray, horizon: int) -> np.ndarray:
    """The action ``horizon`` keyframes ahead (the last one's near a stream's end)."""
    index = np.minimum(np.arange(len(truth)) + horizon, len(truth) - 1)
    return truth[index]


def stream_figures(
    answers: Sequence[np.ndarray], truths: Sequence[np.ndarray], num_classes: int
) -> dict[str, float]:
    """Every figure of the module docstring (fractions in [0, 1]; ``delay`` in keyframes)."""
    answer_all = np.concatenate([np.asarray(a) for a in answers])
    truth_all = np.concatenate([np.asarray(t) for t in truths])
    out: dict[str, float] = {
        "keyframe": float(np.mean(answer_all == truth_all)),
        "keyframe_balanced": balanced_accuracy(truth_all, answer_all, num_classes),
        "edit": float(np.mean([edit_score(a, t) for a, t in zip(answers, truths, strict=True)])),
    }
    for overlap in OVERLAPS:
        hits = alarms = misses = 0
        for a, t in zip(answers, truths, strict=True):
            h, f, m = overlap_counts(np.asarray(a), np.asarray(t), overlap)
            hits, alarms, misses = hits + h, alarms + f, misses + m
        precision = hits / max(hits + alarms, 1)
        recall = hits / max(hits + misses, 1)
        f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
        out[f"f1@{round(100 * overlap)}"] = float(f1)
    ends = [
        bool(a[end - 1] == label)
        for a, t in zip(answers, truths, strict=True)
        for label, _, end in segments_of(np.asarray(t))
    ]
    out["segment_end"] = float(np.mean(ends))
    delays = [d for a, t in zip(answers, truths, strict=True) for d in boundary_delays(a, t)]
    out["delay"] = float(np.median([d for d, _ in delays])) if delays else 0.0
    out["settled"] = float(np.mean([s for _, s in delays])) if delays else 1.0
    return out


def next_action(
    answers: Sequence[np.ndarray], truths: Sequence[np.ndarray], horizon: int
) -> float | None:
    """The prediction head's share right on the coming segment's action, before boundaries."""
    right = []
    for a, t in zip(answers, truths, strict=True):
        segments = segments_of(np.asarray(t))
        for (_, _, end), (following, _, _) in itertools.pairwise(segments):
            right += [bool(x == following) for x in a[max(0, end - horizon) : end]]
    return float(np.mean(right)) if right else None


def head_stream_figures(
    answers: Mapping[str, Sequence[np.ndarray]],
    truths: Sequence[np.ndarray],
    num_classes: int,
    horizon: int,
) -> dict[str, Any]:
    """``{head: figures}``: recognition against the truth, prediction against it ``horizon``
    keyframes ahead (with ``next_action``)."""
    out: dict[str, Any] = {
        "recognition": stream_figures(answers["recognition"], truths, num_classes)
    }
    if "prediction" in answers:
        targets = [ahead(np.asarray(t), horizon) for t in truths]
        figures: dict[str, float | None] = dict(
            stream_figures(answers["prediction"], targets, num_classes)
        )
        figures["next_action"] = next_action(answers["prediction"], truths, horizon)
        out["prediction"] = figures
    return out
