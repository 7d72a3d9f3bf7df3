"""One training run end to end: load a dataset, split it, train, evaluate, report.

MANIAC has a fixed split (demos 01-10 / 11-13 / 14-15 of every action, as the
folders are). MSRC-9 has none published: the paper's protocol is a random 8/1/1
split, drawn here per seed and stratified by class, and ``folds`` gives the
stratified k-fold cross-validation that ``gnet reproduce`` also runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sklearn.model_selection import StratifiedKFold, train_test_split

from scene_graph import InputSpec
from training.checkpoint import save_checkpoint
from training.data.dataset import SPLITS, Dataset, maniac_dataset
from training.data.labelled import LabelledSequence
from training.data.msrc9 import CLASSES, load_msrc9, msrc9_spec, msrc9_split
from training.data.windows import Window, make_windows
from training.demo_answers import extra_figures
from training.evaluate import Predictions, early_prediction, gnet_demo_answers, predict
from training.recipe import Recipe
from training.report import write_report
from training.train import TrainedModel, train


@dataclass(frozen=True)
class Prepared:
    """A dataset split three ways, as sequences and as featurized windows."""

    dataset: str
    spec: InputSpec
    classes: list[str]
    heads: int
    sequences: dict[str, list[LabelledSequence]]
    windows: dict[str, list[Window]]
    source: Dataset | None = None
    """The sequence dataset it was made from (None for MSRC-9's graphs)."""


def _prepare(
    dataset: str,
    spec: InputSpec,
    classes: list[str],
    heads: int,
    sequences: dict[str, list[LabelledSequence]],
    horizon: int,
    source: Dataset | None = None,
) -> Prepared:
    windows = {s: make_windows(sequences[s], spec, classes, horizon) for s in SPLITS}
    return Prepared(dataset, spec, classes, heads, sequences, windows, source)


def prepare_dataset(dataset: Dataset, recipe: Recipe) -> Prepared:
    """Windows of a sequence dataset (MANIAC's or a folder's), in its own vocabulary."""
    spec = dataset.vocabulary.input_spec(
        temporal_edges=recipe.temporal_edges,
        position_features=recipe.position_features,
        relation_changes=recipe.relation_changes,
    )
    return _prepare(dataset.name, spec, dataset.classes, 2, dataset.splits, recipe.horizon, dataset)


def prepare_maniac(data_root: Path, recipe: Recipe) -> Prepared:
    return prepare_dataset(maniac_dataset(data_root), recipe)


def msrc9_folds(
    graphs: list[LabelledSequence], folds: int, seed: int
) -> list[dict[str, list[LabelledSequence]]]:
    """Stratified k-fold CV; a stratified ninth of each training part validates."""
    labels = [g.label for g in graphs]
    splits = []
    for rest, test in StratifiedKFold(folds, shuffle=True, random_state=seed).split(graphs, labels):
        train_idx, val = train_test_split(
            rest, test_size=1 / 9, stratify=[labels[i] for i in rest], random_state=seed
        )
        splits.append(
            {
                "training": [graphs[i] for i in train_idx],
                "validation": [graphs[i] for i in val],
                "test": [graphs[i] for i in test],
            }
        )
    return splits


def prepare_msrc9(
    data_root: Path,
    recipe: Recipe,
    seed: int,
    split: dict[str, list[LabelledSequence]] | None = None,
) -> Prepared:
    if split is None:
        split = msrc9_split(load_msrc9(data_root), seed)
    return _prepare("msrc9", msrc9_spec(), list(CLASSES), 1, split, recipe.horizon)


def prepare(dataset: str | Dataset, data_root: Path, recipe: Recipe, seed: int) -> Prepared:
    if isinstance(dataset, Dataset):
        return prepare_dataset(dataset, recipe)
    if dataset == "maniac":
        return prepare_maniac(data_root, recipe)
    if dataset == "msrc9":
        return prepare_msrc9(data_root, recipe, seed)
    raise ValueError(f"unknown dataset {dataset!r}")


@dataclass(frozen=True)
class RunResult:
    trained: TrainedModel
    predictions: dict[str, Predictions]
    metrics: dict[str, Any]


def run(
    data: Prepared,
    recipe: Recipe,
    seed: int,
    out: Path | None = None,
    progress: bool = True,
) -> RunResult:
    """Train on ``data``, evaluate every split, and write the report to ``out``."""
    trained = train(
        recipe,
        data.spec,
        data.classes,
        data.windows["training"],
        data.windows["validation"],
        seed=seed,
        heads=data.heads,
        progress=progress,
    )
    predictions = {split: predict(trained.model, data.windows[split]) for split in SPLITS}
    early = None
    extra: dict[str, dict[str, dict[str, Any]]] = {}
    if data.source is not None:  # sequences: figures per demo and early ones
        extra = {
            split: extra_figures(
                gnet_demo_answers(trained.model, data.sequences[split], data.spec, data.classes),
                len(data.classes),
            )
            for split in SPLITS
        }
        early = early_prediction(
            trained.model, data.sequences["test"], data.spec, data.classes, recipe.horizon
        )
    metrics: dict[str, Any]
    if out is not None:
        metrics = write_report(out, data.dataset, trained, predictions, early, extra)
        save_checkpoint(
            out / "checkpoint",
            trained.model,
            data.spec,
            data.classes,
            {"dataset": data.dataset, "seed": seed, "recipe": recipe.to_dict()},
        )
    else:
        metrics = {
            "splits": {
                split: {
                    h: {**m.to_dict(), **extra.get(split, {}).get(h, {})}
                    for h, m in p.metrics(len(data.classes)).items()
                }
                for split, p in predictions.items()
            },
            "early_prediction": early or {},
            "seconds": trained.seconds,
            "seconds_to_best": trained.seconds_to_best,
            "best_epoch": trained.best_epoch,
        }
    return RunResult(trained, predictions, metrics)
