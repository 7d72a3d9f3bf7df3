"""Windows to torch tensors, through the contract's own ``batch_graphs``."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from scene_graph import GraphArrays, batch_graphs
from training.data.windows import Window


@dataclass(frozen=True)
class TensorBatch:
    x: Tensor
    edge_index: Tensor
    edge_type: Tensor
    batch: Tensor
    num_graphs: int
    recognition: Tensor
    prediction: Tensor
    index: Tensor  # positions of the batch's windows in the list they came from


def to_tensors(graph: GraphArrays) -> tuple[Tensor, Tensor, Tensor, Tensor, int]:
    """``x, edge_index, edge_type, batch, num_graphs`` of a (batched) graph."""
    sizes = torch.from_numpy(graph.graph_sizes)
    batch = torch.repeat_interleave(torch.arange(len(sizes)), sizes)
    return (
        torch.from_numpy(graph.x),
        torch.from_numpy(graph.edge_index),
        torch.from_numpy(graph.edge_type),
        batch,
        graph.num_graphs,
    )


def collate(windows: Sequence[Window], index: Sequence[int] | None = None) -> TensorBatch:
    x, edge_index, edge_type, batch, num_graphs = to_tensors(
        batch_graphs([w.graph for w in windows])
    )
    return TensorBatch(
        x,
        edge_index,
        edge_type,
        batch,
        num_graphs,
        recognition=torch.tensor([w.recognition for w in windows]),
        prediction=torch.tensor([w.prediction for w in windows]),
        index=torch.as_tensor(range(len(windows)) if index is None else index),
    )


def iterate_batches(
    windows: Sequence[Window], batch_size: int, generator: np.random.Generator | None = None
) -> Iterator[TensorBatch]:
    """Batches in order, or shuffled by ``generator`` (seeded, so runs repeat)."""
    order = np.arange(len(windows)) if generator is None else generator.permutation(len(windows))
    for start in range(0, len(order), batch_size):
        chosen = order[start : start + batch_size]
        yield collate([windows[i] for i in chosen], chosen.tolist())
