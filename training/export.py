"""ONNX export of a trained model, driven by its tensor contract (``scene_graph.contract``).

Every graph is exported with the dynamo exporter (``torch.onnx.export(...,
dynamo=True)``) under the names, dtypes and dynamic dimensions its
:class:`~scene_graph.contract.GraphContract` gives, and that contract is what
the manifest records, so the names live in one place:

* ``model.onnx`` of a GNet: the graph inputs (x [N, F], edge_index [2, E],
  edge_type [E], graph_sizes [B]) → ``recognition_probs`` and
  ``prediction_probs`` [B, C];
* ``model.onnx`` of a temporal model: one step, the same inputs and ``state``
  [B, S] → both heads and ``state_out`` [B, S];
* ``encoder.onnx``: the graph inputs → ``embedding`` [B, latent].

The graph count is taken from ``graph_sizes``' shape, never from a value, so
the exported graph has no data-dependent size. (The legacy TorchScript exporter
turns ``index_add`` into a ScatterND without ``add`` and silently gives wrong
numbers; the dynamo exporter does not.) The parity gate is :mod:`training.parity`.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch_geometric.nn import global_mean_pool

from scene_graph import GraphArrays, InputSpec
from scene_graph.contract import GraphContract, encoder_contract, model_contract
from training.model import GNet
from training.model.temporal import TemporalGNet

OPSET = 18


def _batch_vector(graph_sizes: Tensor) -> tuple[Tensor, int]:
    num_graphs = graph_sizes.shape[0]
    return torch.repeat_interleave(torch.arange(num_graphs), graph_sizes), num_graphs


def head_classes(model: GNet, classes: list[str]) -> dict[str, list[str]]:
    """The heads a GNet has: a recognition-only model (MSRC-9) has one."""
    if model.config.num_prediction_classes:
        return {"recognition": list(classes), "prediction": list(classes)}
    return {"recognition": list(classes)}


def gnet_contracts(
    model: GNet, spec: InputSpec, classes: list[str]
) -> tuple[GraphContract, GraphContract]:
    """``model.onnx``'s and ``encoder.onnx``'s contracts for a GNet."""
    return (
        model_contract(spec, head_classes(model, classes), opset=OPSET),
        encoder_contract(spec, model.config.latent_channels, opset=OPSET),
    )


class ProbabilitiesGraph(nn.Module):
    """GNet as the service runs it: class probabilities of each head."""

    def __init__(self, model: GNet) -> None:
        super().__init__()
        self.model = model

    def forward(
        self, x: Tensor, edge_index: Tensor, edge_type: Tensor, graph_sizes: Tensor
    ) -> tuple[Tensor, ...]:
        batch, num_graphs = _batch_vector(graph_sizes)
        out = self.model(x, edge_index, edge_type, batch, num_graphs)
        if out.prediction is None:
            return (out.recognition.exp(),)
        return out.recognition.exp(), out.prediction.exp()


class EncoderGraph(nn.Module):
    """The encoder alone: one embedding per graph (mean of μ over its nodes)."""

    def __init__(self, model: GNet) -> None:
        super().__init__()
        self.model = model

    def forward(
        self, x: Tensor, edge_index: Tensor, edge_type: Tensor, graph_sizes: Tensor
    ) -> Tensor:
        batch, num_graphs = _batch_vector(graph_sizes)
        mu, _ = self.model.encode(x, edge_index, edge_type)
        embedding: Tensor = global_mean_pool(mu, batch, num_graphs)
        return embedding


class StepGraph(nn.Module):
    """One step of a temporal model: both heads' probabilities and the new state."""

    def __init__(self, model: TemporalGNet) -> None:
        super().__init__()
        self.model = model

    def forward(
        self, x: Tensor, edge_index: Tensor, edge_type: Tensor, graph_sizes: Tensor, state: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        recognition, prediction, new_state = self.model.step(
            x, edge_index, edge_type, graph_sizes, state
        )
        return recognition.exp(), prediction.exp(), new_state


class WindowEncoderGraph(nn.Module):
    """A temporal model's window encoder: the embedding of each window, before the state."""

    def __init__(self, model: TemporalGNet) -> None:
        super().__init__()
        self.model = model

    def forward(
        self, x: Tensor, edge_index: Tensor, edge_type: Tensor, graph_sizes: Tensor
    ) -> Tensor:
        return self.model.embed_windows(x, edge_index, edge_type, graph_sizes)


def feeds_of(example: GraphArrays | dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return example.feeds() if isinstance(example, GraphArrays) else dict(example)


def export_onnx(
    module: nn.Module,
    example: GraphArrays | dict[str, np.ndarray],
    path: Path,
    contract: GraphContract,
) -> dict[str, Any]:
    """Export one graph as ``contract`` describes it; returns the contract for the manifest.

    ``example`` holds every input of the contract (a ``GraphArrays`` for the four
    graph inputs); each string dimension of the contract becomes a dynamic one.
    """
    feeds = feeds_of(example)
    dims = {
        name: torch.export.Dim(name)
        for tensor in contract.inputs
        for name in tensor.shape
        if isinstance(name, str)
    }
    dynamic = {
        tensor.name: {i: dims[d] for i, d in enumerate(tensor.shape) if isinstance(d, str)}
        for tensor in contract.inputs
    }
    module.eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        program = torch.onnx.export(
            module,
            tuple(torch.from_numpy(feeds[name]) for name in contract.input_names),
            dynamo=True,
            opset_version=OPSET,
            input_names=contract.input_names,
            output_names=contract.output_names,
            dynamic_shapes=dynamic,
            verbose=False,
        )
    assert program is not None
    program.save(str(path))
    return contract.model_copy(update={"file": path.name, "opset": OPSET}).to_manifest()
