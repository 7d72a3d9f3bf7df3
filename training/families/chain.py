"""The ``chain`` family, end to end: spec, featurisation, fit, answers, report and publish.

``gnet train --model chain`` reads top to bottom here: :func:`chain_spec` says
what the featurisation reads, :func:`featurize` folds :mod:`scene_graph.chain`
over every training demo (and its augmented copies), :func:`fit` grows the
forests (:mod:`training.families.chain_model`), :func:`answers` is what they
say after every keyframe of a demo, :func:`train_chain` writes the report
folder, and :func:`publish_chain` exports, gates and publishes
(:mod:`training.families.chain_export`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scene_graph import Keyframe
from scene_graph.chain import ChainFeaturizer
from scene_graph.chain_spec import ChainSpec
from scene_graph.contract import chain_contract
from training.data.dataset import Dataset, Vocabulary, maniac_dataset
from training.data.labelled import LabelledSequence
from training.data.maniac import ACTIONS, OBJECT_LABELS
from training.demo_answers import HEADS, DemoAnswers, sequence_answers
from training.families.chain_model import ChainForests, ChainRecipe, fit_forests, samples_of
from training.perturb import _rebuild, add_spurious_object

CHAIN_DEFAULT = ChainRecipe()
MANIAC_HANDS = ("Hand", "Arm", "Body")
MANIAC_TOOLS = ("Knife", "Spoon", "Chopper")


def chain_spec(recipe: ChainRecipe = CHAIN_DEFAULT) -> ChainSpec:
    """The spec of a MANIAC chain model."""
    return ChainSpec(
        object_labels=list(OBJECT_LABELS),
        relations=["touching"],
        null_relations=["no_connection"],
        hand_labels=list(MANIAC_HANDS),
        tool_labels=list(MANIAC_TOOLS),
        object_classes=recipe.object_classes,
        positions=recipe.positions,
    )


def chain_spec_for(vocabulary: Vocabulary, recipe: ChainRecipe = CHAIN_DEFAULT) -> ChainSpec:
    """The spec of a chain model over a dataset's vocabulary, hand and tool labels included
    (MANIAC's vocabulary gives :func:`chain_spec`'s spec)."""
    return ChainSpec(
        object_labels=list(vocabulary.object_labels),
        relations=list(vocabulary.relations),
        null_relations=list(vocabulary.null_relations),
        hand_labels=list(vocabulary.hand_labels),
        tool_labels=list(vocabulary.tool_labels),
        object_classes=recipe.object_classes,
        positions=recipe.positions,
    )


def without_positions(demo: LabelledSequence) -> LabelledSequence:
    """The demo as a perception pipeline without depth or tracking boxes would send it."""
    keyframes = [
        Keyframe(nodes=[n.model_copy(update={"position": None}) for n in k.nodes], edges=k.edges)
        for k in demo.sequence.keyframes
    ]
    return _rebuild(demo, keyframes, list(demo.labels))


def rescaled(demo: LabelledSequence, factor: float, shift: float = 0.0) -> LabelledSequence:
    """Every coordinate multiplied by ``factor`` and shifted (another unit, another origin)."""
    keyframes = [
        Keyframe(
            nodes=[
                n.model_copy(
                    update={"position": tuple(factor * c + shift for c in n.position)}
                    if n.position is not None
                    else {}
                )
                for n in k.nodes
            ],
            edges=k.edges,
        )
        for k in demo.sequence.keyframes
    ]
    return _rebuild(demo, keyframes, list(demo.labels))


def featurize(featurizer: ChainFeaturizer, demos: Sequence[LabelledSequence]) -> list[np.ndarray]:
    return [featurizer.sequence_features(d.sequence.keyframes) for d in demos]


def augmented(
    demos: Sequence[LabelledSequence], recipe: ChainRecipe, spec: ChainSpec, seed: int
) -> list[LabelledSequence]:
    """The training demos and, per ``recipe.augment``, their perturbed copies."""
    rng = np.random.default_rng(seed)
    out = list(demos)
    for kind in recipe.augment:
        if kind == "no_positions":
            out += [without_positions(d) for d in demos]
        elif kind == "spurious":
            out += [
                add_spurious_object(d, rng, spec.object_labels, spec.relations[0]) for d in demos
            ]
        else:
            raise ValueError(f"unknown augmentation {kind!r}; expected no_positions, spurious")
    return out


@dataclass(frozen=True)
class TrainedChain:
    recipe: ChainRecipe
    spec: ChainSpec
    classes: list[str]
    forests: ChainForests
    seed: int
    seconds: float

    @property
    def featurizer(self) -> ChainFeaturizer:
        return ChainFeaturizer(self.spec)


def fit(
    recipe: ChainRecipe,
    spec: ChainSpec,
    classes: list[str],
    training: Sequence[LabelledSequence],
    seed: int,
) -> TrainedChain:
    started = time.perf_counter()
    if missing := sorted(set(classes) - {d.label for d in training}):
        raise ValueError(f"no training demo of {missing}")
    demos = augmented(training, recipe, spec, seed)
    rows = featurize(ChainFeaturizer(spec), demos)
    samples = samples_of(rows, demos, classes, recipe.horizon)
    forests = fit_forests(recipe, samples, len(classes), seed)
    return TrainedChain(recipe, spec, classes, forests, seed, time.perf_counter() - started)


def answers(trained: TrainedChain, demos: Sequence[LabelledSequence]) -> list[DemoAnswers]:
    """Both heads' class after every keyframe of each demo."""
    featurizer = trained.featurizer
    out = []
    for demo, rows in zip(demos, featurize(featurizer, demos), strict=True):
        proba = trained.forests.predict_proba(rows)
        out.append(
            sequence_answers(
                demo.name,
                trained.classes.index(demo.label),
                {h: proba[h].argmax(axis=1) for h in HEADS},
            )
        )
    return out


def robustness(
    trained: TrainedChain, demos: list[LabelledSequence], seed: int
) -> dict[str, list[DemoAnswers]]:
    """The test demos as recorded and under each perturbation ``gnet cv`` reports."""
    from training.perturb import repeat_every_keyframe

    rng = np.random.default_rng(seed)
    spec = trained.spec
    return {
        "clean": answers(trained, demos),
        "repeated": answers(trained, [repeat_every_keyframe(d) for d in demos]),
        "spurious": answers(
            trained,
            [add_spurious_object(d, rng, spec.object_labels, spec.relations[0]) for d in demos],
        ),
        "no_positions": answers(trained, [without_positions(d) for d in demos]),
        "rescaled": answers(trained, [rescaled(d, 1000.0, 7.0) for d in demos]),
    }


def run_chain_cv(
    splits: dict[str, list[LabelledSequence]],
    seed: int,
    options: dict[str, Any],
    vocabulary: Vocabulary | None = None,
) -> dict[str, list[DemoAnswers]]:
    """One ``gnet cv`` unit: fit on the fold's training and validation demos, answer its test.

    Without a ``vocabulary`` it is MANIAC's model, exactly as before datasets were folders.
    """
    recipe = CHAIN_DEFAULT.with_overrides(**options)
    spec = chain_spec(recipe) if vocabulary is None else chain_spec_for(vocabulary, recipe)
    classes = list(ACTIONS) if vocabulary is None else list(vocabulary.actions)
    trained = fit(recipe, spec, classes, splits["training"] + splits["validation"], seed)
    return robustness(trained, splits["test"], seed)


def train_chain(
    data_root: Path, recipe: ChainRecipe, seed: int, out: Path, dataset: Dataset | None = None
) -> tuple[TrainedChain, dict[str, list[LabelledSequence]], dict[str, Any]]:
    """``gnet train --model chain``: fit on the training and validation splits of ``dataset``
    (default MANIAC under ``data_root``), as each ``gnet cv`` unit does: the forests choose
    nothing on validation, so holding it out would only waste demos. Report every split
    (validation's figures are then on demos it was fit on; the report says so), write ``out``.
    """
    from training.report import _plot_confusion
    from training.temporal_experiment import _markdown, plot_confusions, split_metrics

    dataset = dataset or maniac_dataset(data_root)
    sequences = dataset.splits
    classes = dataset.classes
    fit_on = sequences["training"] + sequences["validation"]
    trained = fit(recipe, chain_spec_for(dataset.vocabulary, recipe), classes, fit_on, seed)
    metrics = {
        "dataset": dataset.name,
        "family": "chain",
        "seed": seed,
        "classes": classes,
        "recipe": recipe.to_dict(),
        "spec": trained.spec.model_dump(),
        "best_epoch": 0,
        "seconds": trained.seconds,
        "fit_on": {"splits": ["training", "validation"], "demos": [d.name for d in fit_on]},
        "splits": {
            s: split_metrics(answers(trained, d), len(classes)) for s, d in sequences.items()
        },
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    report = _markdown(metrics).replace("Temporal GNet", "Event-chain model (ExtraTrees)")
    fitted = (
        f"Fit on the training and validation demos ({len(fit_on)}: "
        f"{', '.join(d.name for d in fit_on)}); nothing is chosen on validation, so its "
        "figures below are on demos the model was fit on. Only test is held out.\n"
    )
    report = report.replace(", best epoch 0", "").replace("\n\n", f"\n\n{fitted}\n", 1)
    (out / "report.md").write_text(report)
    plot_confusions(metrics, out, _plot_confusion)
    return trained, sequences, metrics


def publish_chain(
    store: Any,
    name: str,
    trained: TrainedChain,
    sequences: dict[str, list[LabelledSequence]],
    metrics: dict[str, Any],
    data_root: Path,
    report_dir: Path,
    alias: str | None = None,
    dataset: Dataset | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Export the forests, gate them on every prefix of every test demo, publish."""
    source = dataset or maniac_dataset(data_root)
    from training.families.chain_export import check_prefixes, export_forests
    from training.publish import Export, headline_metrics, publish_exported

    featurizer = trained.featurizer
    classes = {"recognition": trained.classes, "prediction": trained.classes}
    contract = chain_contract(featurizer.num_features, classes)
    rows = featurize(featurizer, sequences["test"])

    def describe(folder: Path) -> None:
        description = {
            "family": "chain",
            "spec": trained.spec.model_dump(),
            "classes": classes,
            "recipe": trained.recipe.to_dict(),
            "dataset": source.name,
        }
        (folder / "model.json").write_text(json.dumps(description, indent=2) + "\n")

    export = Export(
        "model",
        trained.forests,
        {},  # the forests need no example input
        contract,
        lambda path: check_prefixes(trained.forests, path, contract, rows),
    )
    return publish_exported(
        store,
        name,
        family="chain",
        spec=trained.spec,
        classes=classes,
        exports=[export],
        write_checkpoint=describe,
        training={
            "dataset": source.name,
            "seed": trained.seed,
            "recipe": trained.recipe.to_dict(),
            "seconds": trained.seconds,
            "features": featurizer.num_features,
            "state_size": featurizer.state_size,
        },
        metrics=headline_metrics(metrics),
        dataset=source,
        data_root=data_root,
        report_dir=report_dir,
        alias=alias,
        exporter=lambda forests, _example, path, c: export_forests(forests, path, c),
    )
