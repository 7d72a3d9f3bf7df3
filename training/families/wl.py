"""The ``wl`` family: the Weisfeiler-Lehman subtree kernel + SVM over GNet's windows.

Recognition only (its answer is reported for the prediction head too). It chooses
``h`` and ``C`` by inner cross-validation on the demos it is fit on, so it fits on
the fold's training and validation demos together; nothing is held out for it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from scene_graph import InputSpec
from training.baselines.wl import WLClassifier
from training.data.dataset import Vocabulary
from training.data.labelled import LabelledSequence
from training.data.step_windows import step_windows
from training.data.windows import make_windows
from training.demo_answers import HEADS, DemoAnswers, windowed_answers
from training.families.protocol import Splits


@dataclass(frozen=True)
class WLRecipe:
    """Nothing to choose by hand: the kernel's grids are :class:`WLClassifier`'s own."""

    def to_dict(self) -> dict[str, Any]:
        return {}


@dataclass(frozen=True)
class TrainedWL:
    classifier: WLClassifier
    spec: InputSpec
    classes: list[str]


@dataclass(frozen=True)
class WLFamily:
    name: ClassVar[str] = "wl"
    reads: ClassVar[str] = "windows of W keyframes as unlabelled-edge graphs"
    prediction_head: ClassVar[bool] = False
    demo_rule: ClassVar[str] = "majority vote of windows"
    step: ClassVar[str] = "window"
    perturbations: ClassVar[tuple[str, ...]] = ()

    vocabulary: Vocabulary
    graphs: bool = False
    recipe: WLRecipe = field(default_factory=WLRecipe)

    @classmethod
    def build(cls, vocabulary: Vocabulary, options: dict[str, Any], graphs: bool) -> WLFamily:
        return cls(vocabulary, graphs)

    @property
    def spec(self) -> InputSpec:
        # One graph at a time on single graphs, as MSRC-9's own spec reads them.
        if self.graphs:
            return self.vocabulary.input_spec(window=1, temporal_edges=False)
        return self.vocabulary.input_spec()

    def fit(self, splits: Splits, seed: int) -> TrainedWL:
        spec, classes = self.spec, list(self.vocabulary.actions)
        windows = make_windows(splits["training"] + splits["validation"], spec, classes)
        classifier = WLClassifier(seed=seed).fit(
            [w.graph for w in windows], np.array([w.recognition for w in windows])
        )
        return TrainedWL(classifier, spec, classes)

    def answers(
        self, trained: TrainedWL, sequences: Sequence[LabelledSequence]
    ) -> list[DemoAnswers]:
        newest = [step_windows(d.sequence.keyframes, trained.spec) for d in sequences]
        # One kernel transform for every window of every demo.
        predicted = trained.classifier.predict([g for graphs in newest for g in graphs])
        out, offset = [], 0
        for demo, graphs in zip(sequences, newest, strict=True):
            mine = predicted[offset : offset + len(graphs)]
            offset += len(graphs)
            out.append(
                windowed_answers(
                    demo.name,
                    trained.classes.index(demo.label),
                    {h: mine for h in HEADS},
                    trained.spec.window,
                    len(trained.classes),
                )
            )
        return out

    def exports(self, trained: TrainedWL, reference: Sequence[LabelledSequence]) -> None:
        return None  # a kernel over the training graphs: nothing the service can run

    def describe(self, trained: TrainedWL) -> dict[str, Any]:
        return {
            "family": self.name,
            "reads": self.reads,
            "recipe": {"iterations": trained.classifier.iterations_, "C": trained.classifier.C_},
            "spec": trained.spec.model_dump(),
            "classes": trained.classes,
        }
