"""``gnet train --model temporal``: one temporal model on the folder layout of ``--data-dir``.

Trains on ``training/``, keeps the best epoch on ``validation/``, and writes
the report folder: ``metrics.json`` (for every split and head the figures of
:mod:`training.demo_answers`, with ``balanced`` kept as the old name of
``window_balanced``), ``report.md``, the learning curves, and the checkpoint.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scene_graph import InputSpec
from training.checkpoint import save_checkpoint
from training.data.dataset import Dataset, Vocabulary, maniac_dataset, maniac_vocabulary
from training.data.labelled import LabelledSequence
from training.data.maniac import ACTIONS
from training.data.step_windows import StepSequence, make_step_sequences
from training.demo_answers import HEADS, DemoAnswers, sequence_answers
from training.experiment import SPLITS
from training.sequence_report import plot_confusions, sequence_report, split_metrics
from training.train_temporal import TemporalRecipe, TrainedTemporal, predict_steps, train_temporal

CLASSES = list(ACTIONS)


@dataclass(frozen=True)
class TemporalRun:
    trained: TrainedTemporal
    sequences: dict[str, list[LabelledSequence]]
    answers: dict[str, list[DemoAnswers]]
    metrics: dict[str, Any]
    dataset: Dataset | None = None


def temporal_spec(recipe: TemporalRecipe, vocabulary: Vocabulary | None = None) -> InputSpec:
    return (vocabulary or maniac_vocabulary()).input_spec(
        position_features=recipe.position_features,
        relation_changes=recipe.relation_changes,
        node_positions=recipe.node_positions,
    )


def answers_of(
    trained: TrainedTemporal, demos: list[LabelledSequence], steps: list[StepSequence]
) -> list[DemoAnswers]:
    probabilities = predict_steps(trained.model, steps)
    classes = trained.classes
    return [
        sequence_answers(d.name, classes.index(d.label), {h: p[h].argmax(axis=1) for h in HEADS})
        for d, p in zip(demos, probabilities, strict=True)
    ]


def run_temporal_training(
    data_root: Path,
    recipe: TemporalRecipe,
    seed: int,
    out: Path,
    progress: bool = True,
    dataset: Dataset | None = None,
) -> TemporalRun:
    """Train on ``dataset`` (default MANIAC under ``data_root``) and write ``out``."""
    from training.report import plot_confusion, plot_learning_curves

    dataset = dataset or maniac_dataset(data_root)
    classes = dataset.classes
    spec = temporal_spec(recipe, dataset.vocabulary)
    sequences = dataset.splits
    steps = {s: make_step_sequences(sequences[s], spec, classes, recipe.horizon) for s in SPLITS}
    trained = train_temporal(
        recipe, spec, classes, steps["training"], steps["validation"], seed, progress=progress
    )
    answers = {s: answers_of(trained, sequences[s], steps[s]) for s in SPLITS}
    metrics = {
        "dataset": dataset.name,
        "family": "temporal",
        "seed": seed,
        "classes": classes,
        "recipe": recipe.to_dict(),
        "model": trained.config.to_dict(),
        "spec": spec.model_dump(),
        "best_epoch": trained.best_epoch,
        "seconds": trained.seconds,
        "seconds_to_best": float(
            next(h["seconds"] for h in trained.history if h["epoch"] == trained.best_epoch)
        ),
        "splits": {s: split_metrics(a, len(classes)) for s, a in answers.items()},
        "history": trained.history,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out / "report.md").write_text(sequence_report(metrics))
    history = [
        {**h, **{k.replace("_window_balanced", "_balanced"): v for k, v in h.items()}}
        for h in trained.history
    ]
    plot_learning_curves(history, out / "learning_curves.png")
    plot_confusions(metrics, out, plot_confusion)
    save_checkpoint(
        out / "checkpoint",
        trained.model,
        spec,
        classes,
        {"dataset": dataset.name, "seed": seed, "recipe": recipe.to_dict()},
    )
    return TemporalRun(trained, sequences, answers, metrics, dataset)


def publish_temporal(
    store: Any,
    name: str,
    run: TemporalRun,
    data_root: Path,
    report_dir: Path,
    alias: str | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Export the step and encoder, gate them on every test demo, publish (family temporal)."""
    from training.families.temporal import TemporalFamily
    from training.publish import publish_family

    trained = run.trained
    source = run.dataset or maniac_dataset(data_root)
    family = TemporalFamily(source.vocabulary, trained.recipe)
    return publish_family(
        store,
        name,
        family.exports(trained, run.sequences["test"]),
        dataset=source,
        metrics=run.metrics,
        data_root=data_root,
        report_dir=report_dir,
        alias=alias,
    )
