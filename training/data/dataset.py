"""The one in-memory form of a sequence dataset that every family trains on.

A :class:`Dataset` is labelled sequences split three ways plus the vocabulary
they are written in. MANIAC's GraphML loader and the folder of the API's own
JSON (:mod:`training.data.folder`) and MSRC-9's graphs (:mod:`training.data.msrc9`) are
converters into it, so ``gnet train``, ``gnet cv`` and ``gnet reproduce`` have one path
through training whichever they read. :func:`training.data.sources.open_dataset` turns a
``--dataset`` argument (a known name or a path) into one; it lives apart so that this
module, imported by every converter, imports none of them.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scene_graph import InputSpec
from training.data.labelled import LabelledSequence

SPLITS = ("training", "validation", "test")


@dataclass(frozen=True)
class Vocabulary:
    """What a model is built to read: the dataset's labels, relations and actions."""

    object_labels: tuple[str, ...]
    relations: tuple[str, ...]
    null_relations: tuple[str, ...]
    actions: tuple[str, ...]
    hand_labels: tuple[str, ...] = ()
    tool_labels: tuple[str, ...] = ()

    def input_spec(self, window: int = 4, **flags: Any) -> InputSpec:
        """The graph families' spec over this vocabulary (MANIAC's flags by default)."""
        return InputSpec(
            object_labels=list(self.object_labels),
            relations=list(self.relations),
            null_relations=list(self.null_relations),
            window=window,
            symmetric=True,
            **flags,
        )

    def to_dict(self) -> dict[str, list[str]]:
        return {k: list(v) for k, v in self.__dict__.items()}


def maniac_vocabulary() -> Vocabulary:
    from training.data.maniac import ACTIONS, OBJECT_LABELS

    return Vocabulary(
        object_labels=OBJECT_LABELS,
        relations=("touching",),
        null_relations=("no_connection",),
        actions=ACTIONS,
        hand_labels=("Hand", "Arm", "Body"),
        tool_labels=("Knife", "Spoon", "Chopper"),
    )


@dataclass(frozen=True)
class Dataset:
    """Labelled sequences split three ways, in one vocabulary."""

    name: str
    vocabulary: Vocabulary
    splits: dict[str, list[LabelledSequence]]
    files: tuple[Path, ...] = field(default=(), repr=False)
    """The files it was read from, hashed for provenance (relative to ``root``)."""
    root: Path = Path(".")
    folds: int | None = None
    """The fold count ``dataset.json`` declares for ``gnet cv`` (None: the command's own)."""
    test_folds: tuple[tuple[str, ...], ...] | None = None
    """The test folds ``gnet cv`` must use, by sequence name: ``dataset.json``'s ``folds``
    as lists of names, or one fold per ``source.group`` (leave one group out)."""

    @property
    def classes(self) -> list[str]:
        return list(self.vocabulary.actions)

    def demos(self) -> list[LabelledSequence]:
        """Every sequence, the splits pooled in their order (what ``gnet cv`` folds)."""
        return [d for split in SPLITS for d in self.splits[split]]

    def counts(self) -> dict[str, int]:
        """Sequences per action, in the vocabulary's order."""
        seen = Counter(d.label for d in self.demos())
        return {a: seen[a] for a in self.vocabulary.actions}

    def fingerprint(self) -> str:
        """sha256 over the files: their paths relative to the root and their bytes."""
        digest = hashlib.sha256()
        for path in sorted(self.files):
            digest.update(str(path.relative_to(self.root)).encode() + b"\0")
            digest.update(path.read_bytes())
        return f"sha256:{digest.hexdigest()}"

    def provenance(self) -> dict[str, Any]:
        """What a published version records about the data it was trained on."""
        return {
            "name": self.name,
            "hash": self.fingerprint(),
            "sequences_per_action": self.counts(),
            "splits": {s: len(v) for s, v in self.splits.items()},
        }


def maniac_dataset(data_root: Path) -> Dataset:
    """MANIAC's GraphML demos, converted: the fixed split of its folders."""
    from training.data.maniac import load_maniac

    folder = data_root / "maniac"
    return Dataset(
        name="maniac",
        vocabulary=maniac_vocabulary(),
        splits=load_maniac(data_root),
        files=tuple(sorted(folder.glob("**/GraphML.xml"))),
        root=data_root,
    )
