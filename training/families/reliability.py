"""How often each action is right where it leads a young segment, on held-out training demos.

A segment's first keyframes say little about what the hand is doing, and the model's
answer there has favourites: on the folds' validation demos and streams, an answer
of *pushing* in a segment's first three keyframes was right 29-35 % of the time (the
hand moves an object before the action shows whether it pushes, hides, uncovers or
puts it on top), where every other action led there was right 55-99 % of the time.
Each such false start breaks a true segment into two. The decoder
(``SegmentDecoding.young_reliability``, :mod:`scene_graph.segments`) lets an action
take the answer in a young segment only where it was right at least
``reliability_floor`` of the time at that age.

The shares are estimated when the family trains, by cross-fitting: the training
demos are dealt into ``reliability_parts`` parts (by class, seeded); for each part
the forests are grown again on the other parts' demos and their augmented copies
(the rows already featurised for training, horizon 0: one forest a chain) and answer
the part's demos and their copies. Where the leader of the recognition answer at segment age ``a``
(fresh keyframes since the demo began or its segment chain restarted) is action
``c``, ``c``'s share at ``a`` counts a hit when ``c`` is the demo's action; each share
starts from one hit in two (an action never seen leading there is not held back at a
floor of 0.5).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from training.data.labelled import LabelledSequence
from training.families.chain_model import ChainRecipe, fit_forests, samples_of


def segment_ages(fresh: np.ndarray, restarted: np.ndarray) -> np.ndarray:
    """The segment age of each keyframe: fresh keyframes read since the sequence began or
    its segment chain last restarted (the decoder's count: a repeat does not age it)."""
    ages = np.zeros(len(fresh), dtype=np.int64)
    for t in range(1, len(fresh)):
        ages[t] = 0 if restarted[t] else ages[t - 1] + int(bool(fresh[t]))
    return ages


def deal(demos: Sequence[LabelledSequence], parts: int, seed: int) -> np.ndarray:
    """Each demo's part: each class's demos shuffled, then dealt round."""
    rng = np.random.default_rng([23, seed])
    part = np.zeros(len(demos), dtype=np.int64)
    for label in sorted({d.label for d in demos}):
        mine = [i for i, d in enumerate(demos) if d.label == label]
        for k, i in enumerate(rng.permutation(mine)):
            part[i] = k % parts
    return part


def young_reliability(
    recipe: ChainRecipe,
    classes: list[str],
    demos: Sequence[LabelledSequence],
    rows: Sequence[np.ndarray],
    ages: Sequence[np.ndarray],
    originals: int,
    seed: int,
    stream_features: int | None,
) -> list[list[float]]:
    """``[class][age]`` for ages below ``recipe.young_keyframes``, from the training
    sequences ``demos`` in :func:`~training.families.chain.augmented`'s order (the
    ``originals`` first, then each augmentation's copies of them, then any streams),
    their features ``rows`` and each keyframe's segment age ``ages`` (-1: not read).
    A copy is in its original's part (:func:`deal`); a stream, which chains demos of
    several parts, is in none, so in no sub-fit."""
    k, young = len(classes), recipe.young_keyframes
    dealt = np.tile(
        deal(demos[:originals], recipe.reliability_parts, seed), 1 + len(recipe.augment)
    )
    parts = np.full(len(demos), -1, dtype=np.int64)
    parts[: len(dealt)] = dealt
    hits, seen = np.ones((k, young)), np.full((k, young), 2.0)
    index = {c: i for i, c in enumerate(classes)}
    for p in range(int(parts.max()) + 1):
        held = [int(i) for i in np.flatnonzero(parts == p)]
        kept = [int(i) for i in np.flatnonzero((parts != p) & (parts >= 0))]
        if not len(held) or not len(kept):
            continue
        samples = samples_of([rows[i] for i in kept], [demos[i] for i in kept], classes, 0)
        forests = fit_forests(recipe, samples, k, seed + 31 * (p + 1), stream_features)
        for i in held:
            use = (ages[i] >= 0) & (ages[i] < young)
            leader = forests.predict_proba(rows[i][use])["recognition"].argmax(1)
            label = np.array([index[x] for x in demos[i].labels])[use]
            np.add.at(seen, (leader, ages[i][use]), 1.0)
            np.add.at(hits, (leader, ages[i][use]), leader == label)
    return (hits / seen).round(4).tolist()
