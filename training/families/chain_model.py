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

    def with_overrides(self, **overrides: Any) -> ChainRecipe:
        return replace(self, **{k: v for k, v in overrides.items() if v is not None})

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["augment"] = list(self.augment)
        return out


@dataclass
class ChainForests:
    """One fitted forest per head; the heads share one when their targets agree."""

    forests: dict[str, ExtraTreesClassifier]
    num_classes: int
    shared: bool = field(default=False)

    def predict_proba(self, features: np.ndarray) -> dict[str, np.ndarray]:
        x = np.asarray(features, dtype=np.float32)
        out: dict[str, np.ndarray] = {}
        for head, forest in self.forests.items():
            proba = np.zeros((len(x), self.num_classes))
            proba[:, forest.classes_.astype(np.int64)] = forest.predict_proba(x)
            out[head] = proba.astype(np.float32)
        return out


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


def fit_forests(recipe: ChainRecipe, samples: Samples, num_classes: int, seed: int) -> ChainForests:
    rec, pred = samples.targets["recognition"], samples.targets["prediction"]
    recognition = _grow(recipe, samples, rec, seed)
    if np.array_equal(rec, pred):
        return ChainForests({h: recognition for h in HEADS}, num_classes, shared=True)
    prediction = _grow(recipe, samples, pred, seed + 7)
    return ChainForests({"recognition": recognition, "prediction": prediction}, num_classes)
