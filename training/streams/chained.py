"""Streams made of single demos chained end to end, as a camera that never stops sees them.

Each stream chains 4 to 6 demos of different actions in a random order (a
seeded :class:`numpy.random.Generator`, so a fold and seed always give the
same streams). At each boundary the next demo's tracks either

* ``cut``: are all new (its ids offset past every id the stream has used), or
* ``carried``: keep the id of the previous demo's track of the same class in
  its last keyframe, for the hand and every object whose class was there (one
  to one, in order of first sight), so the scene itself does not announce the
  boundary; the rest are new.

A camera keeps its units: every demo's positions are rescaled so that its
spread (the RMS distance of its first positioned keyframe's nodes to their
centroid) is the stream's first demo's. The keyframe labels are the demos'; the
stream's ``source.segments`` says where each demo lies.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from scene_graph import Edge, Keyframe, Node, Segment, Source
from scene_graph import Sequence as SceneSequence
from training.data.labelled import LabelledSequence

Boundary = Literal["cut", "carried"]
BOUNDARIES: tuple[Boundary, ...] = ("cut", "carried")
STREAMS_PER_FOLD = 8
"""Streams of each boundary kind made of one fold's test demos."""


def demo_spread(keyframes: Sequence[Keyframe]) -> float | None:
    """RMS distance to the centroid of the first keyframe with two positioned nodes."""
    for keyframe in keyframes:
        xy = np.array([n.position[:2] for n in keyframe.nodes if n.position is not None])
        if len(xy) >= 2:
            spread = float(np.sqrt(np.mean(np.sum((xy - xy.mean(axis=0)) ** 2, axis=1))))
            if spread > 0 and np.isfinite(spread):
                return spread
    return None


def _track_order(keyframes: Sequence[Keyframe]) -> list[Node]:
    """Each track's first node, in order of first sight."""
    first: dict[int, Node] = {}
    for keyframe in keyframes:
        for node in keyframe.nodes:
            first.setdefault(node.id, node)
    return list(first.values())


def _carried_ids(
    previous: Sequence[Keyframe], demo: Sequence[Keyframe], hand_labels: set[str]
) -> dict[int, int]:
    """The demo's track id → the previous demo's id it continues (same class, one to one):
    the hand's last track, and each object whose class the previous demo's last keyframe
    shows."""
    waiting: dict[str, list[int]] = {}
    for node in previous[-1].nodes:
        waiting.setdefault(node.label, []).append(node.id)
    for keyframe in reversed(previous):  # a hand out of the last keyframe is still the hand
        for node in keyframe.nodes:
            if node.label in hand_labels and node.label not in waiting:
                waiting[node.label] = [node.id]
    carried: dict[int, int] = {}
    for node in _track_order(demo):
        ids = waiting.get(node.label)
        if ids:
            carried[node.id] = ids.pop(0)
    return carried


def _relabelled(keyframe: Keyframe, ids: dict[int, int], factor: float) -> Keyframe:
    nodes = [
        Node(
            id=ids[n.id],
            label=n.label,
            position=None
            if n.position is None
            else (factor * n.position[0], factor * n.position[1], factor * n.position[2]),
        )
        for n in keyframe.nodes
    ]
    edges = [
        Edge(source=ids[e.source], target=ids[e.target], relation=e.relation)
        for e in keyframe.edges
    ]
    return Keyframe(nodes=nodes, edges=edges)


def chain_demos(
    name: str, demos: Sequence[LabelledSequence], boundary: Boundary, hand_labels: Sequence[str]
) -> LabelledSequence:
    """One stream of ``demos`` in this order."""
    if boundary not in BOUNDARIES:
        raise ValueError(f"boundary {boundary!r}: expected one of {list(BOUNDARIES)}")
    keyframes: list[Keyframe] = []
    labels: list[str] = []
    segments: list[Segment] = []
    reference = None
    next_id = 0
    for demo in demos:
        frames = demo.sequence.keyframes
        spread = demo_spread(frames)
        reference = reference or spread
        factor = reference / spread if reference and spread else 1.0
        carried = (
            _carried_ids(keyframes[segments[-1].start :], frames, set(hand_labels))
            if boundary == "carried" and segments
            else {}
        )
        ids: dict[int, int] = {}
        for node in _track_order(frames):
            if node.id in carried:
                ids[node.id] = carried[node.id]
            else:
                ids[node.id] = next_id
                next_id += 1
        next_id = max(next_id, *(i + 1 for i in ids.values()))
        start = len(keyframes)
        keyframes += [_relabelled(k, ids, factor) for k in frames]
        labels += list(demo.labels)
        segments.append(Segment(action=demo.label, start=start, end=len(keyframes)))
    source = Source(dataset="stream", demo=name, segments=segments)
    sequence = SceneSequence(keyframes=keyframes, source=source)
    return LabelledSequence(name, demos[0].split, sequence, tuple(labels))


def make_streams(
    demos: Sequence[LabelledSequence],
    boundary: Boundary,
    count: int,
    rng: np.random.Generator,
    hand_labels: Sequence[str],
    lengths: tuple[int, int] = (4, 6),
) -> list[LabelledSequence]:
    """``count`` streams of ``lengths[0]`` to ``lengths[1]`` demos of different actions."""
    by_action: dict[str, list[LabelledSequence]] = {}
    for demo in sorted(demos, key=lambda d: d.name):
        by_action.setdefault(demo.label, []).append(demo)
    actions = sorted(by_action)
    if len(actions) < 2:
        raise ValueError(f"streams need demos of two actions at least, got {actions}")
    low, high = min(lengths[0], len(actions)), min(lengths[1], len(actions))
    streams = []
    for index in range(count):
        size = int(rng.integers(low, high + 1))
        chosen = [actions[i] for i in rng.permutation(len(actions))[:size]]
        picked = [by_action[a][int(rng.integers(len(by_action[a])))] for a in chosen]
        streams.append(chain_demos(f"{boundary}-{index}", picked, boundary, hand_labels))
    return streams


def unit_streams(
    test: Sequence[LabelledSequence], fold: int, seed: int, hand_labels: Sequence[str]
) -> dict[str, list[LabelledSequence]]:
    """The streams a ``gnet cv`` unit is scored on: seeded by fold and seed, so every model
    of the unit answers the same streams."""
    return {
        f"stream_{boundary}": make_streams(
            test, boundary, STREAMS_PER_FOLD, np.random.default_rng([fold, seed, k]), hand_labels
        )
        for k, boundary in enumerate(BOUNDARIES)
    }
