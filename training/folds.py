"""Leave-demos-out folds over every MANIAC demo, stratified by action.

All 120 demos (the training, validation and test folders pooled) are dealt
into ``k`` test folds: each action's demos are shuffled once (a fixed seed,
so every model and every training seed sees the same folds) and dealt round
robin, so with 15 demos per action and ``k = 5`` each test fold holds 3 demos
of every action. Each fold's validation demos are then drawn, again per
action, from that fold's own training demos — never from its test fold.

A dataset may declare its test folds instead (``dataset.json``'s ``folds`` as lists of
names, or ``source.group``: :func:`declared_folds`); their validation demos are drawn the
same way.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from training.data.dataset import Dataset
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
    return _with_validation(demos, [fold_of == k for k in range(folds)], validation_per_action)


def declared_folds(
    demos: Sequence[LabelledSequence],
    test_folds: Sequence[Sequence[str]],
    validation_per_action: int = 2,
) -> list[Fold]:
    """The folds whose test demos a dataset names (every demo in exactly one)."""
    fold_of = {name: k for k, fold in enumerate(test_folds) for name in fold}
    names = [d.name for d in demos]
    if sorted(fold_of) != sorted(names):
        raise ValueError("the declared test folds must hold every demo exactly once")
    return _with_validation(
        demos,
        [np.array([fold_of[n] == k for n in names]) for k in range(len(test_folds))],
        validation_per_action,
    )


def dataset_folds(dataset: Dataset, folds: int) -> list[Fold]:
    """``gnet cv``'s folds of ``dataset``: the ones it declares, else ``folds`` drawn."""
    if dataset.test_folds is not None:
        return declared_folds(dataset.demos(), dataset.test_folds)
    return demo_folds(dataset.demos(), folds)


def _with_validation(
    demos: Sequence[LabelledSequence], tested: list[np.ndarray], validation_per_action: int
) -> list[Fold]:
    """Each fold's validation demos, drawn per action from its training demos (a generator
    of its own per fold, so a fold's draw does not depend on the others)."""
    actions = sorted({d.label for d in demos})
    out = []
    for k, test in enumerate(tested):
        rest = [i for i in range(len(demos)) if not test[i]]
        picker = np.random.default_rng(FOLD_SEED + 1 + k)
        validation: set[int] = set()
        for action in actions:
            candidates = [i for i in rest if demos[i].label == action]
            take = min(validation_per_action, len(candidates) - 1)
            validation.update(int(i) for i in picker.choice(candidates, take, replace=False))
        out.append(
            Fold(
                index=k,
                training=[demos[i] for i in rest if i not in validation],
                validation=[demos[i] for i in rest if i in validation],
                test=[demos[i] for i in range(len(demos)) if test[i]],
            )
        )
    return out
