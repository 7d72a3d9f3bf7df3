"""A dataset in the API's own format: a folder of sequence JSON files, or one JSON Lines file.

Every sequence is what ``POST /v1/models/{name}/predict`` takes (a
:class:`scene_graph.Sequence`) with its true action in ``source.action``;
``source.demo`` names it (else the file's name: ``source.dataset`` and ``source.demo``
default to the dataset's and the file's name, so ``{"source": {"action": "pick"}}`` is
enough), ``source.split`` may place it, and ``source.group`` (a subject, a day) folds
``gnet cv`` leave-one-group-out when every sequence names one. An optional
``dataset.json`` beside the data (:mod:`training.data.declared`) declares the vocabulary,
the split and the folds; what it leaves out is inferred from the
data and announced. Everything is checked here, before any training starts:
each refusal is a :class:`DatasetError` naming the file and the field.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

from pydantic import ValidationError

from scene_graph import Sequence, Source
from training.data.dataset import SPLITS, Dataset, Vocabulary
from training.data.declared import DECLARATION, Declaration, read_declaration
from training.data.errors import DatasetError
from training.data.labelled import LabelledSequence
from training.data.test_folds import check_test_folds, declared_test_folds


def _records(path: Path) -> Iterator[tuple[Path, str, object]]:
    """(file, where in it, parsed JSON) of every sequence under ``path``."""
    if path.is_file():
        lines = path.read_text().splitlines()
        for number, line in enumerate(lines, start=1):
            if line.strip():
                yield path, f"line {number}", _parse(path, line, f"line {number}")
        return
    for file in sorted(p for p in path.rglob("*.json") if p.is_file()):
        if file.parent == path and file.name == DECLARATION:
            continue
        yield file, "", _parse(file, file.read_text(), "")


def _parse(path: Path, text: str, where: str) -> object:
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        raise DatasetError(path, f"{where + ': ' if where else ''}not JSON: {error}") from None


def _with_source_defaults(body: object, dataset: str, demo: str | None) -> object:
    """``source.dataset`` and ``source.demo`` filled where a dataset file leaves them out
    (a line of a ``.jsonl`` file has no name of its own: its demo stays required)."""
    if not isinstance(body, dict) or not isinstance(body.get("source"), dict):
        return body
    defaults = {"dataset": dataset, **({"demo": demo} if demo is not None else {})}
    return {**body, "source": {**defaults, **body["source"]}}


def _sequence(path: Path, where: str, body: object) -> Sequence:
    prefix = f"{where}: " if where else ""
    try:
        return Sequence.model_validate(body)
    except ValidationError as error:
        first = error.errors()[0]
        field = ".".join(str(p) for p in first["loc"])
        if not field:  # a check across fields names its own (source.segments[2].start …)
            message = str(first["msg"]).removeprefix("Value error, ")
            raise DatasetError(path, f"{prefix}{message}") from None
        raise DatasetError(path, f"{prefix}{field}: not a sequence: {first['msg']}") from None


def _check_vocabulary(path: Path, where: str, sequence: Sequence, declared: Declaration) -> None:
    prefix = f"{where}: " if where else ""
    labels, relations = declared.object_labels, declared.all_relations
    for k, keyframe in enumerate(sequence.keyframes):
        for i, node in enumerate(keyframe.nodes):
            if labels is not None and node.label not in labels:
                raise DatasetError(
                    path,
                    f"{prefix}keyframes[{k}].nodes[{i}].label: {node.label!r} is not in "
                    f"{DECLARATION} object_labels",
                )
        for i, edge in enumerate(keyframe.edges):
            if relations is not None and edge.relation not in relations:
                raise DatasetError(
                    path,
                    f"{prefix}keyframes[{k}].edges[{i}].relation: {edge.relation!r} is not in "
                    f"{DECLARATION} relations or null_relations",
                )


def _check_actions(file: Path, prefix: str, source: Source, declared: Declaration) -> None:
    """Every action a sequence names is one ``dataset.json`` declares (when it declares any)."""
    if declared.actions is None:
        return
    named = [("source.action", source.action)] if source.action is not None else []
    named += [
        (f"source.segments[{i}].action", s.action) for i, s in enumerate(source.segments or [])
    ]
    for field, action in named:
        if action not in declared.actions:
            raise DatasetError(file, f"{prefix}{field}: {action!r} is not in {DECLARATION} actions")


def read_sequences(
    path: Path, declared: Declaration | None = None
) -> list[tuple[Path, LabelledSequence]]:
    """Every labelled sequence under ``path`` with its file, checked (names unique)."""
    declared = declared or Declaration()
    out: list[tuple[Path, LabelledSequence]] = []
    seen: dict[str, Path] = {}
    dataset = declared.name or path.stem
    for file, where, body in _records(path):
        demo = None if path.is_file() else file.stem
        sequence = _sequence(file, where, _with_source_defaults(body, dataset, demo))
        prefix = f"{where}: " if where else ""
        source = sequence.source
        actions = source.keyframe_actions(len(sequence.keyframes)) if source else None
        if source is None or actions is None:
            raise DatasetError(
                file,
                f"{prefix}source.action: missing (the sequence's true action, or "
                "source.segments: the action of every keyframe)",
            )
        _check_actions(file, prefix, source, declared)
        _check_vocabulary(file, where, sequence, declared)
        name = source.demo if path.is_file() else (source.demo or file.stem)
        if name in seen:
            raise DatasetError(
                file, f"{prefix}source.demo: duplicate sequence name {name!r} (also {seen[name]})"
            )
        seen[name] = file
        labels = tuple(actions)
        keyframe_ids = tuple(source.keyframe_ids or ())
        out.append(
            (file, LabelledSequence(name, source.split or "", sequence, labels, keyframe_ids))
        )
    if not out:
        raise DatasetError(path, "no sequences (*.json files, or lines of a .jsonl file) found")
    return out


def _inferred(demos: list[LabelledSequence], declared: Declaration) -> tuple[Vocabulary, list[str]]:
    """What ``dataset.json`` declares, the rest from the data (and a note of what that was)."""
    nodes = sorted({n.label for d in demos for k in d.sequence.keyframes for n in k.nodes})
    edges = sorted({e.relation for d in demos for k in d.sequence.keyframes for e in k.edges})
    actions = sorted({d.label for d in demos})
    said: list[str] = []

    def pick(
        field: str, declared_value: tuple[str, ...] | None, data: list[str]
    ) -> tuple[str, ...]:
        if declared_value is not None:
            return declared_value
        said.append(f"{field} {data}")
        return tuple(data)

    null = declared.null_relations or ()
    object_labels = pick("object_labels", declared.object_labels, nodes)
    relations = pick("relations", declared.relations, [r for r in edges if r not in null])
    vocabulary = Vocabulary(
        object_labels=object_labels,
        # A spec needs one relation; data without a single edge still trains on labels alone.
        relations=relations or ("touching",),
        null_relations=null,
        actions=pick("actions", declared.actions, actions),
        hand_labels=declared.hand_labels or (),
        tool_labels=declared.tool_labels or (),
    )
    return vocabulary, said


def _assign_splits(
    demos: list[LabelledSequence], declared: Declaration, where: Path
) -> dict[str, list[LabelledSequence]]:
    """Each sequence's split: ``dataset.json``'s, else ``source.split`` (when every sequence
    has one), else one drawn here.

    The drawn split is deterministic: per action, in name order, the last
    2/15 (at least one) test and the 3/15 before them (at least one)
    validation, as MANIAC's 10/3/2.
    """
    named = {d.name: d for d in demos}
    split_of: dict[str, str] = {}
    if declared.split is not None:
        for split, names in declared.split.items():
            for name in names:
                if name not in named:
                    raise DatasetError(where, f"split.{split}: no sequence named {name!r}")
                split_of[name] = split
    elif demos and all(d.split in SPLITS for d in demos):
        split_of = {d.name: d.split for d in demos}
    else:
        by_action: dict[str, list[str]] = {}
        for d in sorted(demos, key=lambda d: d.name):
            by_action.setdefault(d.label, []).append(d.name)
        for action, names in by_action.items():
            if len(names) < 3:
                raise DatasetError(
                    where,
                    f"source.action: {action!r} has {len(names)} sequence(s); a split needs 3 "
                    "(training, validation, test), or declare one in dataset.json",
                )
            test = max(1, round(2 * len(names) / 15))
            validation = max(1, round(3 * len(names) / 15))
            for i, name in enumerate(names):
                rest = len(names) - i
                split_of[name] = (
                    "test"
                    if rest <= test
                    else "validation"
                    if rest <= test + validation
                    else "training"
                )
    if missing := [d.name for d in demos if d.name not in split_of]:
        raise DatasetError(where, f"split: sequences {missing[:3]} are in no split")
    return {s: [_placed(d, s) for d in demos if split_of[d.name] == s] for s in SPLITS}


def _placed(demo: LabelledSequence, split: str) -> LabelledSequence:
    return LabelledSequence(demo.name, split, demo.sequence, demo.labels, demo.keyframe_ids)


def check_splits(dataset: Dataset, where: Path) -> None:
    """Training holds every action, and the other two splits something."""
    actions = dataset.vocabulary.actions
    if len(actions) < 2 or len({d.label for d in dataset.demos()}) < 2:
        raise DatasetError(where, f"source.action: a single action {list(actions)}; need two")
    trained = {d.label for d in dataset.splits["training"]}
    if missing := [a for a in actions if a not in trained]:
        raise DatasetError(where, f"split.training: no training sequence of {missing}")
    for split in ("validation", "test"):
        if not dataset.splits[split]:
            raise DatasetError(where, f"split.{split}: no sequences")


def check_folds(dataset: Dataset, folds: int, where: Path | None = None) -> None:
    """Every action has at least ``folds`` sequences (``gnet cv`` deals them into folds)."""
    counts = Counter(d.label for d in dataset.demos())
    for action in dataset.vocabulary.actions:
        if counts[action] < folds:
            raise DatasetError(
                where or dataset.root,
                f"source.action: {action!r} has {counts[action]} sequence(s), fewer than "
                f"{folds} folds",
            )


def load_folder(path: Path, announce: Callable[[str], None] | None = print) -> Dataset:
    """Read, check and split a folder (or ``.jsonl`` file) of labelled sequences."""
    if not path.exists():
        raise DatasetError(path, "no such folder or file")
    folder = path if path.is_dir() else path.parent
    declared = read_declaration(folder / DECLARATION)
    read = read_sequences(path, declared)
    demos = [d for _, d in read]
    vocabulary, inferred = _inferred(demos, declared)
    actions = vocabulary.actions
    # One order whatever the file system lists: by action, then by name (MANIAC's order).
    ordered = sorted(demos, key=lambda d: (actions.index(d.label), d.name))
    files = [f for f, _ in read] + ([folder / DECLARATION] if declared.present else [])
    dataset = Dataset(
        name=declared.name or path.stem,
        vocabulary=vocabulary,
        splits=_assign_splits(ordered, declared, folder / DECLARATION),
        files=tuple(sorted(set(files))),
        root=folder,
        folds=declared.folds if isinstance(declared.folds, int) else None,
        test_folds=declared_test_folds(read, declared),
    )
    check_splits(dataset, path)
    if isinstance(declared.folds, int):
        check_folds(dataset, declared.folds, folder / DECLARATION)
    if dataset.test_folds is not None:
        check_test_folds(dataset, folder / DECLARATION)
    if announce is not None and inferred:
        announce(f"{path}: inferred (no {DECLARATION} declares them): " + "; ".join(inferred))
    if announce is not None:
        counts = ", ".join(f"{a} {n}" for a, n in dataset.counts().items())
        sizes = ", ".join(f"{s} {len(v)}" for s, v in dataset.splits.items())
        announce(f"{path}: {len(demos)} sequences ({counts}); split {sizes}")
    return dataset
