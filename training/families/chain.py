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
from typing import Any, ClassVar

import numpy as np

from scene_graph.chain_spec import ChainSpec
from scene_graph.contract import chain_contract
from scene_graph.segment_chain import Featurizer, SegmentChainFeaturizer, chain_featurizer
from scene_graph.segments import SegmentDecoder, SegmentDecoding
from scene_graph.turnover import Turnover
from training.data.dataset import Dataset, Vocabulary, maniac_dataset, maniac_vocabulary
from training.data.labelled import LabelledSequence
from training.demo_answers import HEADS, PERTURBATIONS, DemoAnswers, sequence_answers
from training.families.chain_model import ChainForests, ChainRecipe, fit_forests, samples_of
from training.families.reliability import segment_ages, young_reliability
from training.perturb import add_spurious_object, without_positions
from training.streams.chained import BOUNDARIES, make_streams

CHAIN_DEFAULT = ChainRecipe()
MANIAC_HANDS = maniac_vocabulary().hand_labels


def chain_spec(recipe: ChainRecipe = CHAIN_DEFAULT) -> ChainSpec:
    """The spec of a MANIAC chain model."""
    return chain_spec_for(maniac_vocabulary(), recipe)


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
        erratic_onsets=recipe.erratic_onsets,
        positions=recipe.positions,
        decay=recipe.decay,
        context_decay=recipe.context_decay,
        forget_after=recipe.forget_after,
        segments=segment_decoding(recipe),
        segment_chain=Turnover(
            min_one_way=recipe.turnover_one_way, min_handless=recipe.turnover_handless
        )
        if recipe.segment_chain
        else None,
    )


def segment_decoding(recipe: ChainRecipe) -> SegmentDecoding | None:
    if recipe.switch_cost is None:
        return None
    return SegmentDecoding.model_validate(
        {
            "switch_cost": recipe.switch_cost,
            "rule": recipe.switch_rule,
            "settle_keyframes": recipe.settle_keyframes,
            "settle_cost": recipe.settle_cost,
        }
    )


def step_classes(
    spec: ChainSpec, proba: dict[str, np.ndarray], fresh: np.ndarray, restarts: np.ndarray
) -> dict[str, np.ndarray]:
    """Each head's answer after every keyframe: the recognition head decoded into segments
    when the spec says so (what the service answers), else every head's argmax. ``fresh``
    [T]: which keyframes moved the chain, ``restarts`` [T]: which restarted its segment
    chain (the featurizer's ``fresh`` and ``restarted``)."""
    out = {h: proba[h].argmax(axis=1) for h in HEADS}
    if spec.segments is not None:
        decoder = SegmentDecoder(spec.segments, proba["recognition"].shape[1])
        out["recognition"] = decoder.decode(proba["recognition"], fresh, restarts)[:, 0]
    return out


def featurize(featurizer: Featurizer, demos: Sequence[LabelledSequence]) -> list[np.ndarray]:
    return [featurizer.sequence_features(d.sequence.keyframes) for d in demos]


def featurize_aged(
    featurizer: Featurizer, demos: Sequence[LabelledSequence]
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """:func:`featurize`, and each keyframe's segment age (-1 where it repeated the one
    before: the decoder does not read it; :func:`~training.families.reliability.segment_ages`)."""
    rows, ages = [], []
    for demo in demos:
        states = featurizer.sequence_states(demo.sequence.keyframes)
        if not len(states):
            rows.append(np.zeros((0, featurizer.num_features), dtype=np.float32))
            ages.append(np.zeros(0, dtype=np.int64))
            continue
        rows.append(featurizer.features_many(states))
        fresh = featurizer.fresh(states)
        fresh[0] = True
        ages.append(np.where(fresh, segment_ages(fresh, featurizer.restarted(states)), -1))
    return rows, ages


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
    def featurizer(self) -> Featurizer:
        return chain_featurizer(self.spec)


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
    if recipe.training_streams:
        rng = np.random.default_rng(seed + 1000)
        streams: list[LabelledSequence] = []
        for boundary in BOUNDARIES:
            streams += make_streams(
                training, boundary, recipe.training_streams, rng, spec.hand_labels
            )
        demos += streams
        if recipe.spurious_streams:  # a copy of each with one spurious object
            rng = np.random.default_rng(seed + 2000)
            labels, relation = spec.object_labels, spec.relations[0]
            demos += [add_spurious_object(s, rng, labels, relation) for s in streams]
    featurizer = chain_featurizer(training_spec(recipe, spec))
    rows, ages = featurize_aged(featurizer, demos)
    samples = samples_of(rows, demos, classes, recipe.horizon)
    split = featurizer.stream_features if isinstance(featurizer, SegmentChainFeaturizer) else None
    forests = fit_forests(recipe, samples, len(classes), seed, split)
    if recipe.young_keyframes and spec.segments is not None:
        table = young_reliability(recipe, classes, demos, rows, ages, len(training), seed, split)
        decoding = SegmentDecoding.model_validate(
            {
                **spec.segments.model_dump(),
                "young_keyframes": recipe.young_keyframes,
                "young_reliability": table,
                "reliability_floor": recipe.reliability_floor,
            }
        )
        spec = spec.model_copy(update={"segments": decoding})
    return TrainedChain(recipe, spec, classes, forests, seed, time.perf_counter() - started)


def training_spec(recipe: ChainRecipe, spec: ChainSpec) -> ChainSpec:
    """The spec the training sequences are featurized with: the served one, but with
    ``extra_restarts_in_training`` off, a segment chain that restarts only where the tracks
    turned over both ways, and with ``erratic_in_training`` off, every track read."""
    update: dict[str, Any] = {}
    rule = spec.segment_chain
    if not recipe.extra_restarts_in_training and rule is not None:
        update["segment_chain"] = rule.both_ways_only()
    if not recipe.erratic_in_training:
        update["erratic_onsets"] = None
    return spec.model_copy(update=update) if update else spec


def answers(trained: TrainedChain, demos: Sequence[LabelledSequence]) -> list[DemoAnswers]:
    """Both heads' class after every keyframe of each demo."""
    featurizer = trained.featurizer
    out = []
    for demo in demos:
        states = featurizer.sequence_states(demo.sequence.keyframes)
        proba = trained.forests.predict_proba(featurizer.features_many(states))
        out.append(
            sequence_answers(
                demo.name,
                trained.classes.index(demo.label),
                step_classes(
                    trained.spec, proba, featurizer.fresh(states), featurizer.restarted(states)
                ),
            )
        )
    return out


@dataclass(frozen=True)
class ChainFamily:
    """The family table's face of this module (:class:`~training.families.protocol.Family`):
    it chooses nothing on validation, so it fits on training and validation together."""

    name: ClassVar[str] = "chain"
    reads: ClassVar[str] = "role events and relations of every keyframe so far (no window)"
    prediction_head: ClassVar[bool] = True
    demo_rule: ClassVar[str] = "last keyframe"
    step: ClassVar[str] = "keyframe"
    perturbations: ClassVar[tuple[str, ...]] = PERTURBATIONS

    vocabulary: Vocabulary
    recipe: ChainRecipe = CHAIN_DEFAULT

    @classmethod
    def build(cls, vocabulary: Vocabulary, options: dict[str, Any], graphs: bool) -> ChainFamily:
        return cls(vocabulary, CHAIN_DEFAULT.with_overrides(**options))

    def fit(self, splits: dict[str, list[LabelledSequence]], seed: int) -> TrainedChain:
        spec = chain_spec_for(self.vocabulary, self.recipe)
        demos = splits["training"] + splits["validation"]
        return fit(self.recipe, spec, list(self.vocabulary.actions), demos, seed)

    def answers(
        self, trained: TrainedChain, sequences: Sequence[LabelledSequence]
    ) -> list[DemoAnswers]:
        return answers(trained, sequences)

    def exports(self, trained: TrainedChain, reference: Sequence[LabelledSequence]) -> Any:
        """The forests as one ONNX graph, gated on every prefix of every ``reference`` demo."""
        from training.families.chain_export import check_prefixes, export_forests
        from training.publish import Export, Publication

        featurizer = trained.featurizer
        classes = self._classes(trained)
        contract = chain_contract(featurizer.num_features, classes)
        rows = featurize(featurizer, reference)
        description = {k: v for k, v in self.describe(trained).items() if k != "reads"}

        def checkpoint(folder: Path, dataset: str) -> None:
            body = {**description, "dataset": dataset}
            (folder / "model.json").write_text(json.dumps(body, indent=2) + "\n")

        return Publication(
            family=self.name,
            spec=trained.spec,
            classes=classes,
            # The forests need no example input.
            exports=[
                Export(
                    "model",
                    trained.forests,
                    {},
                    contract,
                    lambda path: check_prefixes(trained.forests, path, contract, rows),
                )
            ],
            record={
                "seed": trained.seed,
                "recipe": trained.recipe.to_dict(),
                "seconds": trained.seconds,
                "features": featurizer.num_features,
                "state_size": featurizer.state_size,
            },
            checkpoint=checkpoint,
            exporter=lambda forests, _example, path, c: export_forests(forests, path, c),
        )

    def serving_cost(
        self, trained: TrainedChain, demos: Sequence[LabelledSequence]
    ) -> dict[str, float]:
        """model.onnx size, loaded footprint and step time (``training.families.serving_cost``)."""
        from training.families.serving_cost import serving_cost

        return serving_cost(trained.forests, trained.featurizer, trained.classes, demos)

    def describe(self, trained: TrainedChain) -> dict[str, Any]:
        return {
            "family": "chain",
            "reads": self.reads,
            "spec": trained.spec.model_dump(),
            "classes": self._classes(trained),
            "recipe": trained.recipe.to_dict(),
        }

    @staticmethod
    def _classes(trained: TrainedChain) -> dict[str, list[str]]:
        return {"recognition": trained.classes, "prediction": trained.classes}


def train_chain(
    data_root: Path, recipe: ChainRecipe, seed: int, out: Path, dataset: Dataset | None = None
) -> tuple[TrainedChain, dict[str, list[LabelledSequence]], dict[str, Any]]:
    """``gnet train --model chain``: fit on the training and validation splits of ``dataset``
    (default MANIAC under ``data_root``), as each ``gnet cv`` unit does: the forests choose
    nothing on validation, so holding it out would only waste demos. Report every split
    (validation's figures are then on demos it was fit on; the report says so), write ``out``.
    """
    from training.report import plot_confusion
    from training.sequence_report import plot_confusions, sequence_report, split_metrics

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
        "seconds": trained.seconds,
        "fit_on": {"splits": ["training", "validation"], "demos": [d.name for d in fit_on]},
        "splits": {
            s: split_metrics(answers(trained, d), len(classes)) for s, d in sequences.items()
        },
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    note = (
        f"Fit on the training and validation demos ({len(fit_on)}: "
        f"{', '.join(d.name for d in fit_on)}); nothing is chosen on validation, so its "
        "figures below are on demos the model was fit on. Only test is held out."
    )
    (out / "report.md").write_text(sequence_report(metrics, "Event-chain model (ExtraTrees)", note))
    plot_confusions(metrics, out, plot_confusion)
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
    from training.publish import publish_family

    source = dataset or maniac_dataset(data_root)
    family = ChainFamily(source.vocabulary, trained.recipe)
    return publish_family(
        store,
        name,
        family.exports(trained, sequences["test"]),
        dataset=source,
        metrics=metrics,
        data_root=data_root,
        report_dir=report_dir,
        alias=alias,
    )
