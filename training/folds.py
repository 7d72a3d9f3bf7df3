"""Leave-demos-out folds over every MANIAC demo, stratified by action.

All 120 demos (the training, validation and test folders pooled) are dealt
into ``k`` test folds: each action's demos are shuffled once (a fixed seed,
so every model and every training seed sees the same folds) and dealt round
robin, so with 15 demos per action and ``k = 5`` each test fold holds 3 demos
of every action. Each fold's validation demos are then drawn, again per
action, from that fold's own training demos — never from its test fold.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from training.data.labelled import LabelledSequence

FOLD_SEED = 20211206  # fixed: the folds are part of the protocol, not of a run


@dataclass(frozen=True)
class Fold:
    index: int
    training: list[LabelledSequence]
    validation: list[LabelledSequence]
    test: list[LabelledSequence]

    def as_splits(self) -> dict[str, list[LabelledSequence]]:
        return {"training": self.training, "validation": self.validation, "test": self.test}


def demo_folds(
    demos: Sequence[LabelledSequence], folds: int, validation_per_action: int = 2
) -> list[Fold]:
    """``folds`` leave-demos-out folds, stratified by each demo's action."""
    if folds < 2:
        raise ValueError(f"need at least 2 folds, got {folds}")
    names = [d.name for d in demos]
    if len(set(names)) != len(names):
        raise ValueError("demo names must be unique to tell folds apart")
    by_action: dict[str, list[int]] = defaultdict(list)
    for i, demo in enumerate(demos):
        by_action[demo.label].append(i)
    smallest = min(len(v) for v in by_action.values())
    if smallest < folds:
        raise ValueError(f"an action has only {smallest} demos, fewer than {folds} folds")
    rng = np.random.default_rng(FOLD_SEED)
    fold_of = np.empty(len(demos), dtype=np.int64)
    for action in sorted(by_action):
        members = rng.permutation(sorted(by_action[action], key=lambda i: names[i]))
        fold_of[members] = np.arange(len(members)) % folds
    out = []
    for k in range(folds):
        rest = [i for i in range(len(demos)) if fold_of[i] != k]
        picker = np.random.default_rng(FOLD_SEED + 1 + k)
        validation: set[int] = set()
        for action in sorted(by_action):
            candidates = [i for i in rest if demos[i].label == action]
            take = min(validation_per_action, len(candidates) - 1)
            validation.update(int(i) for i in picker.choice(candidates, take, replace=False))
        out.append(
            Fold(
                index=k,
                training=[demos[i] for i in rest if i not in validation],
                validation=[demos[i] for i in rest if i in validation],
                test=[demos[i] for i in range(len(demos)) if fold_of[i] == k],
            )
        )
    return out
