"""What perception really sends: repeated and dropped keyframes, renumbered
tracks, spurious objects. Used to augment training and to measure robustness.

Each function takes a :class:`LabelledSequence` and returns a new one whose
per-keyframe labels follow their keyframes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from scene_graph import Edge, Keyframe, Node
from scene_graph import Sequence as SceneSequence
from training.data.labelled import LabelledSequence


def rebuild(
    demo: LabelledSequence, keyframes: list[Keyframe], labels: list[str]
) -> LabelledSequence:
    return LabelledSequence(
        demo.name, demo.split, SceneSequence(keyframes=keyframes), tuple(labels)
    )


def resample_keyframes(
    demo: LabelledSequence, rng: np.random.Generator, drop: float, repeat: float
) -> LabelledSequence:
    """Drop each keyframe with probability ``drop`` (never all), repeat each with ``repeat``."""
    keyframes, labels = [], []
    for keyframe, label in zip(demo.sequence.keyframes, demo.labels, strict=True):
        if rng.random() < drop:
            continue
        copies = 2 if rng.random() < repeat else 1
        keyframes += [keyframe] * copies
        labels += [label] * copies
    if not keyframes:
        return demo
    return rebuild(demo, keyframes, labels)


def repeat_every_keyframe(demo: LabelledSequence) -> LabelledSequence:
    """Each keyframe sent twice."""
    keyframes = [k for k in demo.sequence.keyframes for _ in range(2)]
    labels = [label for label in demo.labels for _ in range(2)]
    return rebuild(demo, keyframes, labels)


def add_spurious_object(
    demo: LabelledSequence, rng: np.random.Generator, labels: Sequence[str], relation: str
) -> LabelledSequence:
    """One hallucinated object in every keyframe (one track, a random class), touching
    a random real node of that keyframe, at that node's position when positions are given."""
    track = 1 + max((n.id for k in demo.sequence.keyframes for n in k.nodes), default=0)
    label = str(rng.choice(list(labels)))
    keyframes = []
    for keyframe in demo.sequence.keyframes:
        if not keyframe.nodes:
            keyframes.append(keyframe)
            continue
        host = keyframe.nodes[int(rng.integers(len(keyframe.nodes)))]
        ghost = Node(id=track, label=label, position=host.position)
        keyframes.append(
            Keyframe(
                nodes=[*keyframe.nodes, ghost],
                edges=[*keyframe.edges, Edge(source=host.id, target=track, relation=relation)],
            )
        )
    return rebuild(demo, keyframes, list(demo.labels))


def renumber_tracks(demo: LabelledSequence, rng: np.random.Generator) -> LabelledSequence:
    """Track ids replaced by a random one-to-one map (the same in every keyframe)."""
    ids = sorted({n.id for k in demo.sequence.keyframes for n in k.nodes})
    new = dict(zip(ids, (int(i) for i in rng.choice(2**20, len(ids), replace=False)), strict=True))
    keyframes = [
        Keyframe(
            nodes=[replace(n, id=new[n.id]) for n in k.nodes],
            edges=[replace(e, source=new[e.source], target=new[e.target]) for e in k.edges],
        )
        for k in demo.sequence.keyframes
    ]
    return rebuild(demo, keyframes, list(demo.labels))


def shuffle_lists(demo: LabelledSequence, rng: np.random.Generator) -> LabelledSequence:
    """Nodes and edges of every keyframe listed in another order."""
    keyframes = [
        Keyframe(
            nodes=[k.nodes[i] for i in rng.permutation(len(k.nodes))],
            edges=[k.edges[i] for i in rng.permutation(len(k.edges))],
        )
        for k in demo.sequence.keyframes
    ]
    return rebuild(demo, keyframes, list(demo.labels))


def without_positions(demo: LabelledSequence) -> LabelledSequence:
    """The demo as a perception pipeline without depth or tracking boxes would send it."""
    keyframes = [
        Keyframe(nodes=[replace(n, position=None) for n in k.nodes], edges=k.edges)
        for k in demo.sequence.keyframes
    ]
    return rebuild(demo, keyframes, list(demo.labels))


def rescaled(demo: LabelledSequence, factor: float, shift: float = 0.0) -> LabelledSequence:
    """Every coordinate multiplied by ``factor`` and shifted (another unit, another origin)."""
    keyframes = [
        Keyframe(
            nodes=[
                replace(n, position=_moved(n.position, factor, shift))
                if n.position is not None
                else n
                for n in k.nodes
            ],
            edges=k.edges,
        )
        for k in demo.sequence.keyframes
    ]
    return rebuild(demo, keyframes, list(demo.labels))


def flicker_contacts(
    demo: LabelledSequence, rng: np.random.Generator, relation: str, probability: float = 0.1
) -> LabelledSequence:
    """Contacts that flicker: each ``relation`` edge dropped with ``probability`` in each
    keyframe, as a contact detector near its threshold does."""
    keyframes = [
        Keyframe(
            nodes=k.nodes,
            edges=[e for e in k.edges if e.relation != relation or rng.random() >= probability],
        )
        for k in demo.sequence.keyframes
    ]
    return rebuild(demo, keyframes, list(demo.labels))


def miss_detections(
    demo: LabelledSequence, rng: np.random.Generator, probability: float = 0.05
) -> LabelledSequence:
    """Missed detections: each node dropped with ``probability`` in each keyframe, its edges
    with it."""
    keyframes = []
    for keyframe in demo.sequence.keyframes:
        nodes = [n for n in keyframe.nodes if rng.random() >= probability]
        kept = {n.id for n in nodes}
        edges = [e for e in keyframe.edges if e.source in kept and e.target in kept]
        keyframes.append(Keyframe(nodes=nodes, edges=edges))
    return rebuild(demo, keyframes, list(demo.labels))


def _moved(
    position: tuple[float, float, float], factor: float, shift: float
) -> tuple[float, float, float]:
    x, y, z = position
    return (factor * x + shift, factor * y + shift, factor * z + shift)
