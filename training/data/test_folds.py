"""The test folds a folder dataset declares for ``gnet cv``: ``dataset.json``'s ``folds`` as
lists of sequence names, or one fold per ``source.group`` (leave one group out), checked
before any unit is trained.
"""

from __future__ import annotations

from pathlib import Path

from training.data.dataset import Dataset
from training.data.declared import Declaration
from training.data.errors import DatasetError
from training.data.labelled import LabelledSequence


def declared_test_folds(
    read: list[tuple[Path, LabelledSequence]], declared: Declaration
) -> tuple[tuple[str, ...], ...] | None:
    """``dataset.json``'s test folds, else one per ``source.group`` (groups in name order,
    each fold's sequences in the dataset's order), else None (``gnet cv`` draws them)."""
    if declared.folds is not None:
        return declared.folds if isinstance(declared.folds, tuple) else None
    group = {d.name: d.sequence.source.group if d.sequence.source else None for _, d in read}
    if all(g is None for g in group.values()):
        return None
    for file, demo in read:
        if group[demo.name] is None:
            raise DatasetError(
                file, "source.group: missing; name a group in every sequence or in none"
            )
    names = [d.name for _, d in read]
    return tuple(
        tuple(n for n in names if group[n] == g) for g in sorted({str(g) for g in group.values()})
    )


def check_test_folds(dataset: Dataset, where: Path) -> None:
    """Declared test folds name every sequence once, and each fold leaves every action to
    train on."""
    assert dataset.test_folds is not None
    named = {d.name: d for d in dataset.demos()}
    placed: set[str] = set()
    for k, fold in enumerate(dataset.test_folds):
        if unknown := [n for n in fold if n not in named]:
            raise DatasetError(where, f"folds[{k}]: no sequence named {unknown[0]!r}")
        placed.update(fold)
        trained = {d.label for n, d in named.items() if n not in fold}
        if missing := [a for a in dataset.vocabulary.actions if a not in trained]:
            raise DatasetError(
                where, f"folds[{k}]: holding it out leaves no training sequence of {missing}"
            )
    if missing := [n for n in named if n not in placed]:
        raise DatasetError(where, f"folds: sequences {missing[:3]} are in no test fold")
