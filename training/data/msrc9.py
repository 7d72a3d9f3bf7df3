"""MSRC-9 loader: the TU Dortmund raw files to one single-keyframe sequence per graph.

Files (1-based ids): ``MSRC_9_A.txt`` (edge ``row, col``, both directions
listed), ``MSRC_9_graph_indicator.txt`` (graph of each node),
``MSRC_9_node_labels.txt`` and ``MSRC_9_graph_labels.txt``. The raw labels are
integers without published names, so they become ``"1"`` … ``"10"`` (nodes) and
``"class_1"`` … ``"class_8"`` (graphs). Superpixel adjacency is the only
relation, ``adjacent``. :func:`msrc9_dataset` is the converter into the common
:class:`~training.data.dataset.Dataset` (``gnet cv --dataset msrc9`` folds it as any other).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from sklearn.model_selection import train_test_split

from scene_graph import Edge, InputSpec, Keyframe, Node, Sequence
from training.data.dataset import Dataset, Vocabulary
from training.data.errors import DatasetError
from training.data.labelled import LabelledSequence

NAME = "MSRC_9"
NODE_LABELS = tuple(str(i) for i in range(1, 11))
CLASSES = tuple(f"class_{i}" for i in range(1, 9))
PARTS = ("A", "graph_indicator", "graph_labels", "node_labels")


def msrc9_spec() -> InputSpec:
    """The input spec of an MSRC-9 model: graphs are used one at a time (W = 1)."""
    return InputSpec(
        object_labels=list(NODE_LABELS),
        relations=["adjacent"],
        window=1,
        temporal_edges=False,
        symmetric=True,
    )


def _read_ints(path: Path, columns: int) -> np.ndarray:
    if not path.is_file():
        raise DatasetError(path, "file not found")
    try:
        values = np.loadtxt(path, delimiter=",", dtype=np.int64, ndmin=2)
    except ValueError as error:
        raise DatasetError(
            path, f"not {columns} comma-separated integers a line: {error}"
        ) from None
    if values.shape[1] != columns or values.shape[0] == 0:
        raise DatasetError(path, f"expected {columns} column(s), found shape {values.shape}")
    return values if columns > 1 else values[:, 0]


def load_msrc9(root: Path) -> list[LabelledSequence]:
    """All 221 graphs from ``root/msrc_9``, in file order, each as a one-keyframe sequence."""
    folder = root / "msrc_9"
    edges = _read_ints(folder / f"{NAME}_A.txt", 2)
    graph_of = _read_ints(folder / f"{NAME}_graph_indicator.txt", 1)
    node_labels = _read_ints(folder / f"{NAME}_node_labels.txt", 1)
    graph_labels = _read_ints(folder / f"{NAME}_graph_labels.txt", 1)

    labels_path = folder / f"{NAME}_node_labels.txt"
    if len(node_labels) != len(graph_of):
        raise DatasetError(labels_path, f"{len(node_labels)} labels for {len(graph_of)} nodes")
    if node_labels.min() < 1 or node_labels.max() > len(NODE_LABELS):
        raise DatasetError(labels_path, f"node labels outside 1..{len(NODE_LABELS)}")
    graph_labels_path = folder / f"{NAME}_graph_labels.txt"
    if graph_labels.min() < 1 or graph_labels.max() > len(CLASSES):
        raise DatasetError(graph_labels_path, f"graph labels outside 1..{len(CLASSES)}")
    if graph_of.max() != len(graph_labels):
        raise DatasetError(
            graph_labels_path, f"{len(graph_labels)} labels, {graph_of.max()} graphs"
        )
    if edges.min() < 1 or edges.max() > len(graph_of):
        raise DatasetError(folder / f"{NAME}_A.txt", "edge names a node id out of range")

    graphs = []
    edge_graph = graph_of[edges[:, 0] - 1]
    if np.any(edge_graph != graph_of[edges[:, 1] - 1]):
        raise DatasetError(folder / f"{NAME}_A.txt", "an edge joins nodes of two graphs")
    for graph_id in range(1, len(graph_labels) + 1):
        node_ids = np.flatnonzero(graph_of == graph_id) + 1
        nodes = [Node(id=int(i), label=NODE_LABELS[node_labels[i - 1] - 1]) for i in node_ids]
        pairs = edges[(edge_graph == graph_id) & (edges[:, 0] < edges[:, 1])]
        keyframe = Keyframe(
            nodes=nodes,
            edges=[Edge(source=int(s), target=int(t), relation="adjacent") for s, t in pairs],
        )
        graphs.append(
            LabelledSequence(
                name=f"msrc9_{graph_id:03d}",
                split="all",
                sequence=Sequence(keyframes=[keyframe]),
                labels=(CLASSES[graph_labels[graph_id - 1] - 1],),
            )
        )
    return graphs


def msrc9_split(graphs: list[LabelledSequence], seed: int) -> dict[str, list[LabelledSequence]]:
    """The paper's protocol: a random 8/1/1 split, stratified by class."""
    labels = [g.label for g in graphs]
    index = np.arange(len(graphs))
    rest, test = train_test_split(index, test_size=0.1, stratify=labels, random_state=seed)
    train_idx, val = train_test_split(
        rest, test_size=1 / 9, stratify=[labels[i] for i in rest], random_state=seed
    )
    return {
        "training": [graphs[i] for i in train_idx],
        "validation": [graphs[i] for i in val],
        "test": [graphs[i] for i in test],
    }


def msrc9_vocabulary() -> Vocabulary:
    return Vocabulary(
        object_labels=NODE_LABELS, relations=("adjacent",), null_relations=(), actions=CLASSES
    )


def msrc9_dataset(root: Path) -> Dataset:
    """MSRC-9 as the common dataset: each graph a one-keyframe sequence, split as the paper's
    protocol draws it for seed 0 (what ``gnet cv`` folds is every graph, whatever the split)."""
    graphs = load_msrc9(root)
    splits = {
        name: [LabelledSequence(g.name, name, g.sequence, g.labels, g.keyframe_ids) for g in split]
        for name, split in msrc9_split(graphs, 0).items()
    }
    folder = root / "msrc_9"
    return Dataset(
        name="msrc9",
        vocabulary=msrc9_vocabulary(),
        splits=splits,
        # The four files read, not the rest of the folder (MSRC_9_map_id2im.txt: unread).
        files=tuple(folder / f"{NAME}_{part}.txt" for part in PARTS),
        root=root,
    )
