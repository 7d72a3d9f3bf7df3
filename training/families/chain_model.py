"""The event-chain classifier: extremely randomised trees over :mod:`scene_graph.chain` features.

Geurts, Ernst and Wehenkel, "Extremely randomized trees", Machine Learning 2006,
over the event counters of Ziaeetabar et al.'s enriched semantic event chains
(RAS 2018). Each head is one forest whose answer after keyframe t is

    p(y | x_t) = 1/|T| Σ_{τ ∈ T} p_τ(y | x_t),   T = T_prefix ∪ T_whole,

where the trees ``T_prefix`` were grown on the features after *every* keyframe
of every training demo (each demo weighted as one, however long) and the trees
``T_whole`` on the features of whole demos only. The first answer early; the
second know what a finished action looks like. Their share of the forest,
``whole_share``, was chosen on validation demos (README). Thresholds are
rounded to float32 after fitting, so onnxruntime's float32 trees take every
branch sklearn takes.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from sklearn.ensemble import ExtraTreesClassifier

from training.data.labelled import LabelledSequence
from training.demo_answers import HEADS


@dataclass(frozen=True)
class ChainRecipe:
    """Everything that decides a chain model, with the values chosen on validation demos."""

    trees: int = 300
    whole_share: float = 0.3
    """Share of the forest grown on whole demos (the rest on every prefix)."""
    min_samples_leaf: int = 1
    max_features: str | float = "sqrt"
    augment: tuple[str, ...] = ("no_positions", "spurious")
    """Each training demo also seen without positions, and with one spurious object."""
    object_classes: bool = True
    erratic_onsets: int | None = None
    """Tracks whose contacts begin this often and last no longer are read as no track
    (``ChainSpec.erratic_onsets``); None: every track is read."""
    erratic_in_training: bool = True
    """Whether the training sequences are read so too (off: their spurious copies keep
    their ghost, and the trees learn to read a scene with one)."""
    positions: bool = True
    horizon: int = 1
    decay: float = 1.0
    """The chain's counters fade by this each keyframe (1: a chain over the whole prefix)."""
    context_decay: float | None = None
    """A second, slower chain beside it (``ChainSpec.context_decay``)."""
    forget_after: int | None = None
    """A track absent this many keyframes is let go."""
    training_streams: int = 0
    """Streams of each boundary kind (``cut``, ``carried``) chained from the training demos
    and trained on beside them (:mod:`training.streams.chained`)."""
    spurious_streams: bool = False
    """Each training stream also seen with one spurious object (as ``augment`` does for
    the demos); off for every family (training/families/segments.py says why)."""
    switch_cost: float | None = None
    """The recognition answer decoded into segments with this switch cost
    (:mod:`scene_graph.segments`); None: each keyframe's argmax."""
    switch_rule: str = "sticky"
    """The decoder's rule (``SegmentDecoding.rule``): ``sticky`` or ``margin``."""
    settle_keyframes: int = 0
    settle_cost: float | None = None
    """A segment's first keyframes, and the lead they need to change the answer
    (``SegmentDecoding.settle_keyframes``, ``settle_cost``; margin rule)."""
    young_keyframes: int = 0
    """Margin rule: a segment's first keyframes during which an action that held-out training
    demos found unreliable at that age does not take the answer
    (``SegmentDecoding.young_keyframes``; :mod:`training.families.reliability`)."""
    reliability_floor: float | None = None
    """The held-out share right an action needs there (``SegmentDecoding.reliability_floor``)."""
    reliability_parts: int = 3
    """The parts the training demos are dealt into to estimate it (each held out once)."""
    segment_chain: bool = False
    """A segment chain beside the fading ones (:mod:`scene_graph.segment_chain`), read by a
    forest of its own whose answer the recognition head multiplies with the fading
    chains' forest's (:class:`ChainForests`)."""
    turnover_one_way: int | None = None
    """The segment chain also restarts where this many tracks came, or went, at one
    keyframe (``Turnover.min_one_way``); None: only where they turned over both ways."""
    turnover_handless: int | None = None
    """And, with no hand in the keyframe, where this many came or went, one of them new
    (``Turnover.min_handless``)."""
    extra_restarts_in_training: bool = True
    """Whether the training sequences' segment chains restart at those two too. Off: they
    restart only where the tracks turned over both ways, so more training segments span a
    boundary, as the served ones do wherever a boundary is missed (on the folds'
    validation streams, 5 seeds: +2 keyframe points on carried and cut streams, +1.2 on
    single demos, against training with the served rule)."""
    segment_trees: int = 60
    segment_leaf: int = 3
    segment_max_features: str | float | None = None
    """The segment forest's ``max_features``; None: ``max_features``."""
    stream_weight: float = 0.5
    """The fading chains' forest's exponent in that product (the segment chain's: 1)."""

    def with_overrides(self, **overrides: Any) -> ChainRecipe:
        return replace(self, **{k: v for k, v in overrides.items() if v is not None})

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["augment"] = list(self.augment)
        return out


FLOOR = 0.02
"""Each forest's probabilities are read as FLOOR + (1 - FLOOR) p in a product of them, so
one forest's zero does not veto the other's answer."""


@dataclass
class ChainForests:
    """One fitted forest per head; the heads share one when their targets agree.

    With a ``segment`` forest (over the features from ``stream_features`` on: the segment
    chain's), the recognition head answers the product of the two forests' answers,
    ``p ∝ p̃_segment · p̃_stream ^ stream_weight`` with ``p̃ = FLOOR + (1 - FLOOR) p``:
    the segment's whole evidence, and how the recent keyframes look."""

    forests: dict[str, ExtraTreesClassifier]
    num_classes: int
    shared: bool = field(default=False)
    segment: ExtraTreesClassifier | None = None
    stream_features: int | None = None
    stream_weight: float = 1.0

    def predict_proba(self, features: np.ndarray) -> dict[str, np.ndarray]:
        x = np.asarray(features, dtype=np.float32)
        split = x.shape[1] if self.segment is None else self.stream_features
        out = {head: self._proba(forest, x[:, :split]) for head, forest in self.forests.items()}
        if self.segment is not None:
            mine = self._proba(self.segment, x[:, split:])
            out["recognition"] = product(mine, out["recognition"], self.stream_weight)
        return out

    def _proba(self, forest: ExtraTreesClassifier, x: np.ndarray) -> np.ndarray:
        proba = np.zeros((len(x), self.num_classes))
        proba[:, forest.classes_.astype(np.int64)] = forest.predict_proba(x)
        return proba.astype(np.float32)


def product(first: np.ndarray, second: np.ndarray, weight: float) -> np.ndarray:
    """``p ∝ p̃_first · p̃_second ^ weight``, float32 rows summing to one (as the ONNX graph
    of :mod:`training.families.chain_export` computes it)."""
    floor = np.float32(FLOOR)
    log = np.log(floor + (1 - floor) * first) + np.float32(weight) * np.log(
        floor + (1 - floor) * second
    )
    log -= log.max(axis=1, keepdims=True)
    odds = np.exp(log)
    return (odds / odds.sum(axis=1, keepdims=True)).astype(np.float32)


@dataclass(frozen=True)
class Samples:
    """Feature rows and both heads' targets; ``demo_end`` marks each demo's last row."""

    x: np.ndarray
    targets: dict[str, np.ndarray]
    weight: np.ndarray
    demo_end: np.ndarray


def samples_of(
    rows: Sequence[np.ndarray], demos: Sequence[LabelledSequence], classes: list[str], horizon: int
) -> Samples:
    """``rows[i]`` holds the features after each keyframe of ``demos[i]`` ([T, F]).

    A stream of several actions counts each of its segments (a run of one label) as one
    demo: each weighs as one, and each one's last keyframe is a finished action."""
    index = {name: i for i, name in enumerate(classes)}
    xs, rec, pred, weight, end = [], [], [], [], []
    for x, demo in zip(rows, demos, strict=True):
        labels = np.array([index[label] for label in demo.labels])
        ahead = np.minimum(np.arange(len(labels)) + horizon, len(labels) - 1)
        last = np.append(labels[1:] != labels[:-1], True)
        segment = np.concatenate([[0], np.cumsum(last)[:-1]])
        xs.append(x)
        rec.append(labels)
        pred.append(labels[ahead])
        weight.append(1.0 / np.bincount(segment)[segment])
        end.append(last)
    return Samples(
        x=np.concatenate(xs).astype(np.float32),
        targets={"recognition": np.concatenate(rec), "prediction": np.concatenate(pred)},
        weight=np.concatenate(weight),
        demo_end=np.concatenate(end),
    )


def _snap_thresholds(forest: ExtraTreesClassifier) -> None:
    for tree in forest.estimators_:
        thresholds = tree.tree_.threshold
        thresholds[:] = thresholds.astype(np.float32).astype(np.float64)


def _grow(
    recipe: ChainRecipe, samples: Samples, target: np.ndarray, seed: int
) -> ExtraTreesClassifier:
    whole = max(1, round(recipe.trees * recipe.whole_share)) if recipe.whole_share > 0 else 0
    settings = {
        "min_samples_leaf": recipe.min_samples_leaf,
        "max_features": recipe.max_features,
        "n_jobs": 1,
    }
    prefix = ExtraTreesClassifier(n_estimators=recipe.trees - whole, random_state=seed, **settings)
    prefix.fit(samples.x, target, sample_weight=samples.weight)
    if whole:
        ends = samples.demo_end
        finished = ExtraTreesClassifier(n_estimators=whole, random_state=seed + 1, **settings)
        finished.fit(samples.x[ends], target[ends])
        if not np.array_equal(finished.classes_, prefix.classes_):
            raise ValueError("every class needs a whole training demo")
        forest = copy.copy(prefix)
        forest.estimators_ = [*prefix.estimators_, *finished.estimators_]
        forest.n_estimators = len(forest.estimators_)
    else:
        forest = prefix
    _snap_thresholds(forest)
    return forest


def fit_forests(
    recipe: ChainRecipe,
    samples: Samples,
    num_classes: int,
    seed: int,
    stream_features: int | None = None,
) -> ChainForests:
    """The heads' forests; with ``recipe.segment_chain``, the heads' forests read the first
    ``stream_features`` columns and a segment forest the rest."""
    rec, pred = samples.targets["recognition"], samples.targets["prediction"]
    segment, own = None, samples
    if recipe.segment_chain:
        if stream_features is None:
            raise ValueError("a segment chain recipe needs the fading chains' feature count")
        own = replace(samples, x=samples.x[:, :stream_features])
        mine = replace(samples, x=samples.x[:, stream_features:])
        sized = replace(
            recipe,
            trees=recipe.segment_trees,
            min_samples_leaf=recipe.segment_leaf,
            max_features=recipe.max_features
            if recipe.segment_max_features is None
            else recipe.segment_max_features,
        )
        segment = _grow(sized, mine, rec, seed + 13)
    recognition = _grow(recipe, own, rec, seed)
    if np.array_equal(rec, pred):
        forests = {h: recognition for h in HEADS}
    else:
        forests = {"recognition": recognition, "prediction": _grow(recipe, own, pred, seed + 7)}
    return ChainForests(
        forests,
        num_classes,
        shared=np.array_equal(rec, pred),
        segment=segment,
        stream_features=stream_features if recipe.segment_chain else None,
        stream_weight=recipe.stream_weight,
    )
