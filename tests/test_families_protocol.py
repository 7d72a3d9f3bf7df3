"""One Family protocol (issue 26): every family in the table has its shape, nothing is fitted
in a constructor, and a new family is one class plus one table entry."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from training.baselines.sec import SECClassifier
from training.baselines.wl import WLClassifier
from training.cv import cross_validate
from training.data.dataset import Vocabulary, maniac_vocabulary
from training.data.folder import load_folder
from training.data.labelled import LabelledSequence
from training.demo_answers import HEADS, PERTURBATIONS, DemoAnswers, sequence_answers
from training.families import FAMILIES, Entry
from training.families.protocol import Splits

REPO = Path(__file__).resolve().parents[1]
KITCHEN = REPO / "examples" / "kitchen"
METHODS = ("fit", "answers", "exports", "describe")


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_every_family_has_the_protocols_shape(name: str) -> None:
    family = FAMILIES[name].build(maniac_vocabulary(), {})
    # Variants of the chain family: without object classes, the one that lets go, and the
    # one answering in segments.
    variants = {"chain-roles": "chain", "stream": "chain", "segments": "chain"}
    assert family.name == variants.get(name, name)
    for method in METHODS:
        assert callable(getattr(family, method))
    assert isinstance(family.reads, str) and family.reads
    assert set(family.perturbations) <= set(PERTURBATIONS)
    assert family.vocabulary == maniac_vocabulary()
    assert hasattr(family.recipe, "to_dict")
    # Frozen: a family is its parameters, never changed by fitting.
    with pytest.raises(AttributeError):
        family.vocabulary = maniac_vocabulary()


def test_a_variant_fixes_its_options_under_the_command_lines() -> None:
    roles = FAMILIES["chain-roles"].build(maniac_vocabulary(), {"trees": 7})
    assert roles.recipe.object_classes is False and roles.recipe.trees == 7


def test_the_baselines_fit_in_fit_not_in_their_constructors() -> None:
    sec, wl = SECClassifier(), WLClassifier(seed=3)
    assert not hasattr(sec, "demos") and not hasattr(wl, "kernel_")
    assert sec.fit([[]], [0]) is sec and sec.labels.tolist() == [0]


@dataclass(frozen=True)
class Fitted:
    answer: int


@dataclass(frozen=True)
class MajorityFamily:
    """The most frequent training action, whatever it sees: a family in a dozen lines."""

    name: ClassVar[str] = "majority"
    reads: ClassVar[str] = "nothing"
    prediction_head: ClassVar[bool] = False
    demo_rule: ClassVar[str] = "the commonest training action"
    step: ClassVar[str] = "keyframe"
    perturbations: ClassVar[tuple[str, ...]] = ("repeated",)

    vocabulary: Vocabulary
    recipe: Any = field(default=None)

    @classmethod
    def build(cls, vocabulary: Vocabulary, options: dict[str, Any], graphs: bool) -> Any:
        return cls(vocabulary)

    def fit(self, splits: Splits, seed: int) -> Fitted:
        counts = Counter(d.label for d in splits["training"])
        return Fitted(list(self.vocabulary.actions).index(counts.most_common(1)[0][0]))

    def answers(self, trained: Fitted, sequences: Sequence[LabelledSequence]) -> list[DemoAnswers]:
        actions = list(self.vocabulary.actions)
        return [
            sequence_answers(
                d.name,
                actions.index(d.label),
                {h: np.full(len(d.sequence.keyframes), trained.answer) for h in HEADS},
            )
            for d in sequences
        ]

    def exports(self, trained: Fitted, reference: Sequence[LabelledSequence]) -> None:
        return None

    def describe(self, trained: Fitted) -> dict[str, Any]:
        return {"family": self.name, "answer": trained.answer}


def test_a_new_family_is_one_class_and_one_table_entry(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(FAMILIES, "majority", Entry(MajorityFamily))
    kitchen = load_folder(KITCHEN, announce=None)
    results = cross_validate(["majority"], 3, 1, tmp_path, KITCHEN, progress=False, dataset=kitchen)
    demo = results["models"]["majority"]["recognition"]["demo"]["mean"]
    # Five demos of each of three actions, one of each held out per fold: a third right.
    assert demo == pytest.approx(100 / 3)
    assert "the commonest training action" in (tmp_path / "results.md").read_text()
    robustness = json.loads((tmp_path / "robustness.json").read_text())
    assert set(robustness["majority"]) == {"repeated"}
