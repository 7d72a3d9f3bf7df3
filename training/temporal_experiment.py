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

import numpy as np

from scene_graph import InputSpec
from training.checkpoint import save_checkpoint
from training.data.dataset import Dataset, Vocabulary, maniac_dataset, maniac_vocabulary
from training.data.labelled import LabelledSequence
from training.data.maniac import ACTIONS
from training.data.step_windows import StepSequence, make_step_sequences
from training.demo_answers import HEADS, DemoAnswers, demo_confusion, head_figures, sequence_answers
from training.experiment import SPLITS
from training.metrics import confusion_matrix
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


def split_metrics(answers: list[DemoAnswers], classes: int = len(CLASSES)) -> dict[str, Any]:
    """``{head: {window, window_balanced, balanced, demo, demo_balanced, early, confusion,
    demo_confusion}}`` over ``classes`` actions; ``confusion`` counts steps (as GNet's counts
    windows)."""
    out = {}
    for head in HEADS:
        figures = head_figures(answers, head, classes)
        figures["balanced"] = figures["window_balanced"]  # the name metrics.json had
        truth = np.concatenate([np.full(len(a.steps[head]), a.label) for a in answers])
        steps = np.concatenate([np.asarray(a.steps[head]) for a in answers])
        figures["confusion"] = confusion_matrix(truth, steps, classes).tolist()
        figures["demo_confusion"] = demo_confusion(answers, head, classes).tolist()
        out[head] = figures
    return out


def sequence_report(metrics: dict[str, Any], title: str = "Temporal GNet", note: str = "") -> str:
    """``report.md`` of a family answering at every keyframe (temporal, chain): ``title``,
    the best epoch where ``metrics`` has one, ``note`` (e.g. which demos it was fit on)."""
    epoch = f", best epoch {metrics['best_epoch']}" if "best_epoch" in metrics else ""
    lines = [
        f"# {title} on {metrics['dataset']}: seed {metrics['seed']}{epoch}",
        "",
        *([note, ""] if note else []),
        f"Trained in {metrics['seconds']:.1f} s. `window`: every keyframe's answer; `demo`: the "
        "answer after the last keyframe; `early f`: demos right after a fraction f.",
        "",
        "| head | split | window | window_bal. | demo | demo_bal. | early 0.1 | early 0.5 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for split, heads in metrics["splits"].items():
        for head, m in heads.items():
            cells = [m["window"], m["window_balanced"], m["demo"], m["demo_balanced"]]
            cells += [m["early"]["0.1"], m["early"]["0.5"]]
            lines.append(
                f"| {head} | {split} | " + " | ".join(f"{100 * c:.1f}" for c in cells) + " |"
            )
    return "\n".join(lines) + "\n"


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


def plot_confusions(metrics: dict[str, Any], out: Path, plot: Any) -> None:
    """One PNG per split and head of the demo-level confusion, as GNet's report has."""
    for split, heads in metrics["splits"].items():
        for head, m in heads.items():
            matrix = np.array(m["demo_confusion"])
            path = out / f"confusion_{split}_{head}.png"
            plot(matrix, metrics["classes"], f"{head}, {split} (demos)", path)


def publish_temporal(
    store: Any,
    name: str,
    run: TemporalRun,
    data_root: Path,
    report_dir: Path,
    alias: str | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Export the step and encoder, gate them on every test demo, publish (family temporal)."""
    from training.publish import headline_metrics, publish_exported, temporal_exports

    trained = run.trained
    classes = trained.classes
    source = run.dataset or maniac_dataset(data_root)
    demos = [d.sequence for d in run.sequences["test"]]
    return publish_exported(
        store,
        name,
        family="temporal",
        spec=trained.spec,
        classes={"recognition": classes, "prediction": classes},
        exports=temporal_exports(trained.model, trained.spec, classes, demos),
        write_checkpoint=lambda folder: save_checkpoint(
            folder, trained.model, trained.spec, classes, {"dataset": source.name}
        ),
        training={
            "dataset": source.name,
            "seed": trained.seed,
            "recipe": trained.recipe.to_dict(),
            "model": trained.config.to_dict(),
            "best_epoch": trained.best_epoch,
            "seconds": trained.seconds,
        },
        metrics=headline_metrics(run.metrics),
        dataset=source,
        data_root=data_root,
        report_dir=report_dir,
        alias=alias,
    )
