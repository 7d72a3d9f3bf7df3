"""The ``gnet`` family: the windowed GNet of the default recipe (Akyol et al. 2021).

It reads windows of ``W`` consecutive keyframes merged into one graph, trains on
the training demos and keeps its best validation epoch (:func:`training.train.train`),
and answers a demo by the majority vote of its windows. On single graphs
(MSRC-9: every sequence one keyframe) it reads one graph at a time with
MSRC-9's recipe and one head, as ``gnet reproduce`` trains it there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

from scene_graph import GraphArrays, InputSpec
from training.data.dataset import Vocabulary
from training.data.labelled import LabelledSequence
from training.data.windows import make_windows
from training.demo_answers import DemoAnswers, sequence_answers
from training.evaluate import gnet_demo_answers, gnet_probabilities
from training.families.protocol import Splits, both_heads
from training.recipe import Recipe, recipe_for
from training.train import TrainedModel, train


@dataclass(frozen=True)
class GNetFamily:
    name: ClassVar[str] = "gnet"
    reads: ClassVar[str] = "windows of W keyframes merged into one graph"
    prediction_head: ClassVar[bool] = True
    demo_rule: ClassVar[str] = "majority vote of windows"
    step: ClassVar[str] = "window"
    perturbations: ClassVar[tuple[str, ...]] = ("repeated", "spurious")

    vocabulary: Vocabulary
    recipe: Recipe = field(default_factory=lambda: recipe_for("maniac"))
    graphs: bool = False
    """Single graphs (one keyframe a sequence): windows of one, no temporal edges, one head."""

    @classmethod
    def build(cls, vocabulary: Vocabulary, options: dict[str, Any], graphs: bool) -> GNetFamily:
        recipe = recipe_for("msrc9" if graphs else "maniac").with_overrides(**options)
        return cls(vocabulary, recipe, graphs)

    @property
    def spec(self) -> InputSpec:
        return self.vocabulary.input_spec(
            window=1 if self.graphs else 4,
            temporal_edges=self.recipe.temporal_edges,
            position_features=self.recipe.position_features,
            relation_changes=self.recipe.relation_changes,
        )

    def fit(self, splits: Splits, seed: int) -> TrainedModel:
        spec, classes = self.spec, list(self.vocabulary.actions)
        windows = {
            k: make_windows(splits[k], spec, classes, self.recipe.horizon)
            for k in ("training", "validation")
        }
        return train(
            self.recipe,
            spec,
            classes,
            windows["training"],
            windows["validation"],
            seed,
            heads=1 if self.graphs else 2,
            progress=False,
        )

    def answers(
        self, trained: TrainedModel, sequences: Sequence[LabelledSequence]
    ) -> list[DemoAnswers]:
        return both_heads(
            gnet_demo_answers(trained.model, sequences, trained.spec, trained.classes)
        )

    def keyframe_answers(
        self, trained: TrainedModel, sequences: Sequence[LabelledSequence]
    ) -> list[DemoAnswers]:
        """After every keyframe, the answer on the newest window (a short one at the start):
        what a client streaming to it sees."""
        return both_heads(
            [
                sequence_answers(
                    d.name,
                    trained.classes.index(d.label),
                    {h: p.argmax(axis=1) for h, p in probabilities.items()},
                )
                for d, probabilities in zip(
                    sequences,
                    gnet_probabilities(trained.model, sequences, trained.spec),
                    strict=True,
                )
            ]
        )

    def exports(self, trained: TrainedModel, reference: Sequence[LabelledSequence]) -> Any:
        """Its probabilities and encoder graphs, gated on ``reference``'s windows."""
        windows = make_windows(reference, trained.spec, trained.classes, self.recipe.horizon)
        return self.publication(trained, [w.graph for w in windows])

    def publication(self, trained: TrainedModel, graphs: list[GraphArrays]) -> Any:
        """:meth:`exports` gated on ``graphs`` themselves (``gnet train`` has its windows)."""
        from training.checkpoint import save_checkpoint
        from training.export import head_classes
        from training.publish import Publication, gnet_exports

        model, spec, classes = trained.model, trained.spec, trained.classes
        return Publication(
            family=self.name,
            spec=spec,
            classes=head_classes(model, classes),
            exports=gnet_exports(model, spec, classes, graphs),
            record={
                "seed": trained.seed,
                "recipe": trained.recipe.to_dict(),
                "model": trained.config.to_dict(),
                "best_epoch": trained.best_epoch,
                "seconds": trained.seconds,
            },
            checkpoint=lambda folder, dataset: save_checkpoint(
                folder, model, spec, classes, {"dataset": dataset}
            ),
        )

    def describe(self, trained: TrainedModel) -> dict[str, Any]:
        return {
            "family": self.name,
            "reads": self.reads,
            "recipe": self.recipe.to_dict(),
            "spec": trained.spec.model_dump(),
            "classes": trained.classes,
            "best_epoch": trained.best_epoch,
        }
