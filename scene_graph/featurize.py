"""The one featurization path: scene graphs to model input arrays (numpy only).

Training builds every dataset through :func:`featurize_window`, and the service
calls the same function on request bodies, so what a model sees in production is
exactly what it saw in training.

A window of W keyframes becomes one graph (the paper's merge of consecutive
scene graphs). Every keyframe contributes a copy of its nodes, so a track seen
in four keyframes is four nodes; node features are the one-hot object class.
Spatial edges keep their relation type; ``null_relations`` (such as MANIAC's
``NoConnection``) are accepted but are not edges. Temporal edges join the copies
of one track id in consecutive keyframes, typed by direction. With
``relation_changes``, a relation that starts or ends between two tracks from
one keyframe to the next adds a typed edge between them in the later keyframe.
"""

from __future__ import annotations

from collections.abc import Iterator
from collections.abc import Sequence as SequenceOf
from dataclasses import dataclass

import numpy as np

from scene_graph.contract import GRAPH_INPUTS
from scene_graph.schema import Keyframe, Sequence
from scene_graph.spec import FeaturizationError, InputSpec


@dataclass(frozen=True)
class GraphArrays:
    """One graph, or a batch of graphs laid end to end.

    ``x`` float32 [N, F]; ``edge_index`` int64 [2, E] (row 0 source, row 1
    target, indices into ``x``); ``edge_type`` int64 [E]; ``graph_sizes`` int64
    [B], the node count of each graph, in order.
    """

    x: np.ndarray
    edge_index: np.ndarray
    edge_type: np.ndarray
    graph_sizes: np.ndarray

    @property
    def num_nodes(self) -> int:
        return int(self.x.shape[0])

    @property
    def num_edges(self) -> int:
        return int(self.edge_index.shape[1])

    @property
    def num_graphs(self) -> int:
        return int(self.graph_sizes.shape[0])

    def feeds(self) -> dict[str, np.ndarray]:
        """The arrays by the names of the exported ONNX graphs' inputs."""
        arrays = (self.x, self.edge_index, self.edge_type, self.graph_sizes)
        return dict(zip(GRAPH_INPUTS, arrays, strict=True))


def featurize_window(
    keyframes: SequenceOf[Keyframe], spec: InputSpec, first_index: int = 0
) -> GraphArrays:
    """Merge up to ``spec.window`` consecutive keyframes into one graph.

    ``first_index`` is the position of ``keyframes[0]`` in the caller's
    sequence; it only serves to name the offending field in errors.
    """
    if not keyframes:
        raise FeaturizationError("keyframes", "at least one keyframe is required")
    if len(keyframes) > spec.window:
        raise FeaturizationError(
            "keyframes", f"{len(keyframes)} keyframes exceed the model's window of {spec.window}"
        )
    label_index = {label: i for i, label in enumerate(spec.object_labels)}
    relation_index = {relation: i for i, relation in enumerate(spec.relations)}
    null_relations = set(spec.null_relations)
    temporal_next = len(spec.relations)
    change_base = temporal_next + (2 if spec.temporal_edges else 0)

    classes: list[int] = []
    slots: list[int] = []
    positions: list[tuple[float, float, float]] = []
    sources: list[int] = []
    targets: list[int] = []
    types: list[int] = []
    previous: dict[int, int] = {}  # track id -> node index in the previous keyframe
    previous_pairs: set[tuple[int, int, int]] = set()  # (track, track, relation) there
    first_slot = spec.window - len(keyframes)
    for k, keyframe in enumerate(keyframes):
        where = f"keyframes[{first_index + k}]"
        current: dict[int, int] = {}
        pairs: set[tuple[int, int, int]] = set()
        for j, node in enumerate(keyframe.nodes):
            if node.label not in label_index:
                raise FeaturizationError(
                    f"{where}.nodes[{j}].label",
                    f"unknown object label {node.label!r}",
                    allowed=list(spec.object_labels),
                )
            if spec.node_positions:
                if node.position is None:
                    raise FeaturizationError(
                        f"{where}.nodes[{j}].position",
                        "this model needs every node's position [x, y, z]",
                    )
                positions.append(node.position)
            current[node.id] = len(classes)
            classes.append(label_index[node.label])
            slots.append(first_slot + k)
        for j, edge in enumerate(keyframe.edges):
            if edge.relation in null_relations:
                continue
            if edge.relation not in relation_index:
                raise FeaturizationError(
                    f"{where}.edges[{j}].relation",
                    f"unknown relation {edge.relation!r}",
                    allowed=list(spec.relations) + list(spec.null_relations),
                )
            if edge.source not in current or edge.target not in current:
                missing = edge.source if edge.source not in current else edge.target
                raise FeaturizationError(f"{where}.edges[{j}]", f"names no node with id {missing}")
            sources.append(current[edge.source])
            targets.append(current[edge.target])
            types.append(relation_index[edge.relation])
            a, b = edge.source, edge.target
            if spec.symmetric and a > b:
                a, b = b, a
            pairs.add((a, b, relation_index[edge.relation]))
        if spec.temporal_edges:
            for track, here in current.items():
                if track in previous:
                    sources += [previous[track], here]
                    targets += [here, previous[track]]
                    types += [temporal_next, temporal_next + 1]
        if spec.relation_changes and k > 0:
            # What a semantic event chain records: a relation that begins or ends
            # between two tracks seen in both keyframes, as an edge in this one.
            for ended, changed in ((0, pairs - previous_pairs), (1, previous_pairs - pairs)):
                for a, b, relation in sorted(changed):
                    if a in current and b in current and a in previous and b in previous:
                        kind = change_base + 2 * relation + ended
                        sources += [current[a], current[b]] if spec.symmetric else [current[a]]
                        targets += [current[b], current[a]] if spec.symmetric else [current[b]]
                        types += [kind, kind] if spec.symmetric else [kind]
        previous, previous_pairs = current, pairs

    if not classes:
        raise FeaturizationError("keyframes", "the window holds no nodes")
    x = np.zeros((len(classes), spec.num_node_features), dtype=np.float32)
    x[np.arange(len(classes)), classes] = 1.0
    if spec.position_features:
        x[np.arange(len(classes)), len(spec.object_labels) + np.array(slots)] = 1.0
    if spec.node_positions:
        # Relative to the window's mean, so where the camera stands does not matter.
        xyz = np.array(positions, dtype=np.float64)
        x[:, -3:] = (xyz - xyz.mean(axis=0)).astype(np.float32)
    edges = np.array([sources, targets, types], dtype=np.int64).reshape(3, -1)
    if spec.symmetric:
        spatial = edges[:, edges[2] < temporal_next]
        edges = np.concatenate([edges, spatial[[1, 0, 2]]], axis=1)
    # Sorted and without duplicates, so equal inputs give byte-equal arrays
    # whichever way round a client listed an edge. One int64 key per edge sorts
    # as (source, target, type) do, as np.unique(axis=1) would, at a third of its cost.
    if edges.shape[1]:
        nodes, kinds = len(classes), spec.num_edge_types
        key = np.unique((edges[0] * nodes + edges[1]) * kinds + edges[2])
        edges = np.stack([key // (nodes * kinds), key // kinds % nodes, key % kinds])
    return GraphArrays(
        x=x,
        edge_index=np.ascontiguousarray(edges[:2]),
        edge_type=np.ascontiguousarray(edges[2]),
        graph_sizes=np.array([len(classes)], dtype=np.int64),
    )


def sliding_windows(num_keyframes: int, window: int) -> Iterator[tuple[int, int]]:
    """``(start, stop)`` of every full window, stride 1; one short window if too few."""
    if num_keyframes <= window:
        yield 0, num_keyframes
        return
    for start in range(num_keyframes - window + 1):
        yield start, start + window


def featurize_last_window(sequence: Sequence, spec: InputSpec) -> GraphArrays:
    """The graph a live client asks about: the most recent ``W`` keyframes."""
    start = max(0, len(sequence.keyframes) - spec.window)
    return featurize_window(sequence.keyframes[start:], spec, first_index=start)


def batch_graphs(graphs: SequenceOf[GraphArrays]) -> GraphArrays:
    """Lay graphs end to end, shifting edge indices by the nodes before them."""
    if not graphs:
        raise ValueError("cannot batch zero graphs")
    offsets = np.cumsum([0] + [g.num_nodes for g in graphs[:-1]])
    return GraphArrays(
        x=np.concatenate([g.x for g in graphs], axis=0),
        edge_index=np.concatenate(
            [g.edge_index + offset for g, offset in zip(graphs, offsets, strict=True)], axis=1
        ),
        edge_type=np.concatenate([g.edge_type for g in graphs]),
        graph_sizes=np.concatenate([g.graph_sizes for g in graphs]),
    )
