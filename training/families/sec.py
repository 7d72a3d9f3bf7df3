"""The ``sec`` family: semantic event chains (Aksoy et al. 2011), 1-nearest neighbour.

Recognition only (its answer is reported for the prediction head too). It chooses
nothing, so it keeps the fold's training and validation demos together as its
references; a prefix is compared with the same fraction of every reference.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from training.baselines.sec import SECClassifier
from training.data.dataset import Vocabulary
from training.data.labelled import LabelledSequence
from training.demo_answers import FRACTIONS, HEADS, DemoAnswers, seen_after, sequence_answers
from training.families.protocol import Splits


@dataclass(frozen=True)
class SECRecipe:
    """Nothing to choose: the chain reads ``touching`` edges, the neighbour is the nearest."""

    def to_dict(self) -> dict[str, Any]:
        return {}


@dataclass(frozen=True)
class TrainedSEC:
    classifier: SECClassifier
    classes: list[str]
    references: list[str]


@dataclass(frozen=True)
class SECFamily:
    name: ClassVar[str] = "sec"
    reads: ClassVar[str] = "which pairs touch at each keyframe (the event chain)"
    prediction_head: ClassVar[bool] = False
    demo_rule: ClassVar[str] = "last prefix"
    step: ClassVar[str] = "keyframe"
    perturbations: ClassVar[tuple[str, ...]] = ()

    vocabulary: Vocabulary
    recipe: SECRecipe = field(default_factory=SECRecipe)

    @classmethod
    def build(cls, vocabulary: Vocabulary, options: dict[str, Any], graphs: bool) -> SECFamily:
        return cls(vocabulary)

    def fit(self, splits: Splits, seed: int) -> TrainedSEC:
        classes = list(self.vocabulary.actions)
        references = splits["training"] + splits["validation"]
        classifier = SECClassifier().fit(
            [d.sequence.keyframes for d in references],
            [classes.index(d.label) for d in references],
        )
        return TrainedSEC(classifier, classes, [d.name for d in references])

    def answers(
        self, trained: TrainedSEC, sequences: Sequence[LabelledSequence]
    ) -> list[DemoAnswers]:
        out = []
        for demo in sequences:
            keyframes = demo.sequence.keyframes
            total = len(keyframes)
            # One answer per prefix length that the steps and the fractions need.
            lengths = set(range(1, total + 1)) | {seen_after(float(f), total) for f in FRACTIONS}
            by_length = {
                n: trained.classifier.predict(keyframes[:n], n / total) for n in sorted(lengths)
            }
            steps = np.array([by_length[n] for n in range(1, total + 1)])
            label = trained.classes.index(demo.label)
            out.append(sequence_answers(demo.name, label, {h: steps for h in HEADS}))
        return out

    def exports(self, trained: TrainedSEC, reference: Sequence[LabelledSequence]) -> None:
        return None  # nearest neighbours over the reference demos: nothing the service can run

    def describe(self, trained: TrainedSEC) -> dict[str, Any]:
        return {
            "family": self.name,
            "reads": self.reads,
            "recipe": self.recipe.to_dict(),
            "classes": trained.classes,
            "references": len(trained.references),
        }
