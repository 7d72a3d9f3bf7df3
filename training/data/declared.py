"""``dataset.json``: what a folder dataset declares about itself (every field optional).

    {"name": "kitchen", "object_labels": ["Gripper", "Mug", "Shelf"],
     "relations": ["touching"], "null_relations": ["apart"],
     "actions": ["pick", "place"], "hand_labels": ["Gripper"], "tool_labels": [],
     "split": {"training": [...], "validation": [...], "test": [...]}, "folds": 3}

``folds`` is a count (stratified folds drawn by ``gnet cv``) or the test folds themselves,
as lists of sequence names (``[["anna_1", "anna_2"], ["ben_1", …], …]``: leave one subject,
or one day, out); every sequence in exactly one of them.

A declared vocabulary is a contract: a sequence that steps outside it is
refused (:mod:`training.data.folder`), where an inferred one would silently
grow. ``hand_labels`` and ``tool_labels`` are read by the chain family only.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from training.data.dataset import SPLITS
from training.data.errors import DatasetError

DECLARATION = "dataset.json"
LISTS = ("object_labels", "relations", "null_relations", "actions", "hand_labels", "tool_labels")


@dataclass(frozen=True)
class Declaration:
    present: bool = False
    name: str | None = None
    object_labels: tuple[str, ...] | None = None
    relations: tuple[str, ...] | None = None
    null_relations: tuple[str, ...] | None = None
    actions: tuple[str, ...] | None = None
    hand_labels: tuple[str, ...] | None = None
    tool_labels: tuple[str, ...] | None = None
    split: dict[str, list[str]] | None = None
    folds: int | tuple[tuple[str, ...], ...] | None = None

    @property
    def all_relations(self) -> tuple[str, ...] | None:
        if self.relations is None:
            return None
        return self.relations + (self.null_relations or ())


def _strings(path: Path, field: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise DatasetError(path, f"{field}: expected a list of non-empty strings")
    if len(set(value)) != len(value):
        raise DatasetError(path, f"{field}: holds duplicates")
    return tuple(value)


def _folds(path: Path, folds: Any) -> int | tuple[tuple[str, ...], ...]:
    """A fold count, or test folds as lists of names (none in two folds)."""
    if isinstance(folds, list):
        if len(folds) < 2:
            raise DatasetError(path, f"folds: expected at least 2 test folds, got {len(folds)}")
        groups = tuple(_strings(path, f"folds[{k}]", fold) for k, fold in enumerate(folds))
        seen: dict[str, int] = {}
        for k, fold in enumerate(groups):
            if not fold:
                raise DatasetError(path, f"folds[{k}]: an empty test fold")
            for name in fold:
                if name in seen:
                    raise DatasetError(
                        path, f"folds[{k}]: {name!r} is in test fold {seen[name]} too"
                    )
                seen[name] = k
        return groups
    if not isinstance(folds, int) or isinstance(folds, bool) or folds < 2:
        raise DatasetError(
            path,
            f"folds: expected an integer of at least 2 or a list of test folds (lists of "
            f"sequence names), got {folds!r}",
        )
    return folds


def read_declaration(path: Path) -> Declaration:
    """The declaration at ``path``; an empty one when there is no such file."""
    if not path.is_file():
        return Declaration()
    try:
        body = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise DatasetError(path, f"not JSON: {error}") from None
    if not isinstance(body, dict):
        raise DatasetError(path, "(top level): expected a JSON object")
    known = {"name", "split", "folds", *LISTS}
    if unknown := sorted(set(body) - known):
        raise DatasetError(path, f"{unknown[0]}: unknown field; expected {sorted(known)}")
    fields: dict[str, Any] = {k: _strings(path, k, body[k]) for k in LISTS if k in body}
    labels = fields.get("object_labels")
    for role in ("hand_labels", "tool_labels"):
        if labels is not None and (outside := sorted(set(fields.get(role, ())) - set(labels))):
            raise DatasetError(path, f"{role}: {outside} are not in object_labels")
    if "name" in body:
        if not isinstance(body["name"], str) or not body["name"]:
            raise DatasetError(path, "name: expected a non-empty string")
        fields["name"] = body["name"]
    if "folds" in body:
        fields["folds"] = _folds(path, body["folds"])
    if "split" in body:
        split = body["split"]
        if not isinstance(split, dict) or set(split) - set(SPLITS):
            raise DatasetError(path, f"split: expected an object with keys among {list(SPLITS)}")
        fields["split"] = {s: list(_strings(path, f"split.{s}", v)) for s, v in split.items()}
    return Declaration(present=True, **fields)
