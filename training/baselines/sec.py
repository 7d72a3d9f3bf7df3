"""Semantic event chains (SEC), the baseline of the MANIAC authors.

Implemented after Aksoy, Abramov, Dörr, Ning, Dellen and Wörgötter,
"Learning the semantics of object–action relations by observation", IJRR
30(10), 2011 (§3 the event chain, §5.1 its spatial similarity), as used on
MANIAC by Aksoy, Tamosiunaite and Wörgötter, "Model-free incremental learning
of the semantics of manipulation actions", RAS 71, 2015:

* **Chain.** For every pair of tracks that touch at least once in the demo,
  the row of their relation at every keyframe: ``T`` touching, ``N`` both
  present and not touching, ``A`` one of them absent. Pairs whose relation never
  becomes ``T`` do not change the chain and are left out, as are columns that
  repeat the one before: what is left is the chain of relation changes.
* **Similarity.** Two rows are compared by sliding the shorter over the longer;
  their similarity is the best number of equal entries over the longer row's
  length. Rows of two chains are put in correspondence by the assignment with the
  highest total (the Hungarian method; Aksoy et al. search the permutations), and
  the chains' similarity is that total over the larger row count, in [0, 1].
  Object labels are not used: an event chain is object-agnostic by design.
* **Decision.** The action of the most similar training demo (1-nearest
  neighbour; ties go to the higher mean similarity to the action's demos).

For a prefix (the early curve, and the answer after each keyframe), the chain of
the first ``f`` of a demo is matched against the chains of the first ``f`` of each
training demo. Nothing is learned, so the seed does not matter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from scene_graph import Keyframe

ABSENT, NOT_TOUCHING, TOUCHING = 0, 1, 2


def event_chain(keyframes: Sequence[Keyframe], relation: str = "touching") -> np.ndarray:
    """The SEC of a sequence: [pairs, columns] of ABSENT / NOT_TOUCHING / TOUCHING."""
    touching: list[set[tuple[int, int]]] = []
    present: list[set[int]] = []
    for keyframe in keyframes:
        present.append({node.id for node in keyframe.nodes})
        touching.append(
            {
                (min(e.source, e.target), max(e.source, e.target))
                for e in keyframe.edges
                if e.relation == relation
            }
        )
    pairs = sorted(set().union(*touching))
    if not pairs:
        return np.zeros((0, 1), dtype=np.int8)
    table = np.empty((len(pairs), len(keyframes)), dtype=np.int8)
    for k, (here, touch) in enumerate(zip(present, touching, strict=True)):
        for r, (a, b) in enumerate(pairs):
            table[r, k] = (
                TOUCHING if (a, b) in touch else NOT_TOUCHING if a in here and b in here else ABSENT
            )
    keep = np.ones(table.shape[1], dtype=bool)
    keep[1:] = np.any(table[:, 1:] != table[:, :-1], axis=0)
    return table[:, keep]


def row_similarities(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[rows of a, rows of b]: best shifted share of equal entries of each row pair."""
    if a.shape[1] < b.shape[1]:
        return row_similarities(b, a).T
    longer, shorter = a.shape[1], b.shape[1]
    best = np.zeros((a.shape[0], b.shape[0]))
    for shift in range(longer - shorter + 1):
        equal = a[:, None, shift : shift + shorter] == b[None, :, :]
        best = np.maximum(best, equal.sum(axis=2))
    return best / longer


def chain_similarity(a: np.ndarray, b: np.ndarray) -> float:
    """Aksoy et al.'s spatial similarity of two event chains, in [0, 1]."""
    if a.shape[0] == 0 or b.shape[0] == 0:
        return 1.0 if a.shape[0] == b.shape[0] else 0.0
    scores = row_similarities(a, b)
    rows, cols = linear_sum_assignment(scores, maximize=True)
    return float(scores[rows, cols].sum() / max(a.shape[0], b.shape[0]))


def prefix_length(fraction: float, num_keyframes: int) -> int:
    """Keyframes observed after ``fraction`` of a sequence (at least one)."""
    return max(1, math.ceil(fraction * num_keyframes - 1e-9))


class SECClassifier:
    """1-nearest-neighbour over training demos' event chains (scikit-learn's shape: it has
    no parameters, :meth:`fit` keeps the reference demos, :meth:`predict` answers)."""

    def fit(self, keyframes: Sequence[Sequence[Keyframe]], labels: Sequence[int]) -> SECClassifier:
        self.demos = [list(k) for k in keyframes]
        self.labels = np.asarray(labels)
        self._cache: dict[tuple[int, int], np.ndarray] = {}
        return self

    def _chain(self, demo: int, seen: int) -> np.ndarray:
        key = (demo, seen)
        if key not in self._cache:
            self._cache[key] = event_chain(self.demos[demo][:seen])
        return self._cache[key]

    def predict(self, keyframes: Sequence[Keyframe], fraction: float) -> int:
        """The action of a sequence prefix that is ``fraction`` of its demo."""
        chain = event_chain(keyframes)
        similarity = np.array(
            [
                chain_similarity(chain, self._chain(i, prefix_length(fraction, len(demo))))
                for i, demo in enumerate(self.demos)
            ]
        )
        best = similarity.max()
        tied = np.unique(self.labels[similarity >= best - 1e-12])
        means = [similarity[self.labels == c].mean() for c in tied]
        return int(tied[int(np.argmax(means))])
