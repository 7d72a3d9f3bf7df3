"""The ``temporal`` family: the temporal GNet, one recurrent step per keyframe.

It reads each keyframe's newest window, carries a state from step to step,
trains on the training demos and keeps its best validation epoch
(:func:`training.train_temporal.train_temporal`); its answer on a demo is its last
step's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from scene_graph import InputSpec
from training.data.dataset import Vocabulary
from training.data.labelled import LabelledSequence
from training.data.step_windows import make_step_sequences
from training.demo_answers import HEADS, DemoAnswers, sequence_answers
from training.families.protocol import Splits
from training.train_temporal import (
    TEMPORAL_DEFAULT,
    TemporalRecipe,
    TrainedTemporal,
    predict_steps,
    train_temporal,
)


@dataclass(frozen=True)
class TemporalFamily:
    name: ClassVar[str] = "temporal"
    reads: ClassVar[str] = "every keyframe's newest window, with a state carried between steps"
    prediction_head: ClassVar[bool] = True
    demo_rule: ClassVar[str] = "last step"
    step: ClassVar[str] = "keyframe"
    perturbations: ClassVar[tuple[str, ...]] = ("repeated", "spurious")

    vocabulary: Vocabulary
    recipe: TemporalRecipe = TEMPORAL_DEFAULT

    @classmethod
    def build(cls, vocabulary: Vocabulary, options: dict[str, Any], graphs: bool) -> TemporalFamily:
        return cls(vocabulary, TEMPORAL_DEFAULT.with_overrides(**options))

    @property
    def spec(self) -> InputSpec:
        return self.vocabulary.input_spec(
            position_features=self.recipe.position_features,
            relation_changes=self.recipe.relation_changes,
            node_positions=self.recipe.node_positions,
        )

    def fit(self, splits: Splits, seed: int) -> TrainedTemporal:
        spec, classes = self.spec, list(self.vocabulary.actions)
        data = {
            k: make_step_sequences(splits[k], spec, classes, self.recipe.horizon)
            for k in ("training", "validation")
        }
        return train_temporal(
            self.recipe, spec, classes, data["training"], data["validation"], seed, progress=False
        )

    def answers(
        self, trained: TrainedTemporal, sequences: Sequence[LabelledSequence]
    ) -> list[DemoAnswers]:
        classes = trained.classes
        steps = make_step_sequences(sequences, trained.spec, classes, self.recipe.horizon)
        return [
            sequence_answers(
                d.name, classes.index(d.label), {h: p[h].argmax(axis=1) for h in HEADS}
            )
            for d, p in zip(sequences, predict_steps(trained.model, steps), strict=True)
        ]

    def exports(self, trained: TrainedTemporal, reference: Sequence[LabelledSequence]) -> Any:
        """Its step and window encoder, gated on every step of ``reference``."""
        from training.checkpoint import save_checkpoint
        from training.publish import Publication, temporal_exports

        model, spec, classes = trained.model, trained.spec, trained.classes
        return Publication(
            family=self.name,
            spec=spec,
            classes={"recognition": classes, "prediction": classes},
            exports=temporal_exports(model, spec, classes, [d.sequence for d in reference]),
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

    def describe(self, trained: TrainedTemporal) -> dict[str, Any]:
        return {
            "family": self.name,
            "reads": self.reads,
            "recipe": self.recipe.to_dict(),
            "spec": trained.spec.model_dump(),
            "classes": trained.classes,
            "best_epoch": trained.best_epoch,
        }
