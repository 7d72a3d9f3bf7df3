"""ONNX export of a trained GNet, and the parity gate that a publish must pass.

Two graphs are exported with the dynamo exporter (``torch.onnx.export(...,
dynamo=True)``), both with dynamic numbers of nodes, edges and graphs:

* ``model.onnx``: inputs ``x`` [N, F] float32, ``edge_index`` [2, E] int64,
  ``edge_type`` [E] int64, ``graph_sizes`` [B] int64; outputs
  ``recognition_probs`` and ``prediction_probs`` [B, C] float32;
* ``encoder.onnx``: the same inputs; output ``embedding`` [B, latent], the
  mean of μ over each graph's nodes.

The graph count is taken from ``graph_sizes``' shape, never from a value, so
the exported graph has no data-dependent size. (The legacy TorchScript exporter
turns ``index_add`` into a ScatterND without ``add`` and silently gives wrong
numbers; the dynamo exporter does not.)
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch_geometric.nn import global_mean_pool

from scene_graph import GraphArrays, batch_graphs
from training.model import GNet

INPUTS = ["x", "edge_index", "edge_type", "graph_sizes"]
MODEL_OUTPUTS = ["recognition_probs", "prediction_probs"]
ENCODER_OUTPUTS = ["embedding"]
OPSET = 18


def _batch_vector(graph_sizes: Tensor) -> tuple[Tensor, int]:
    num_graphs = graph_sizes.shape[0]
    return torch.repeat_interleave(torch.arange(num_graphs), graph_sizes), num_graphs


def output_names(model: GNet) -> list[str]:
    """The heads a model has: a recognition-only model (MSRC-9) has one output."""
    return MODEL_OUTPUTS if model.config.num_prediction_classes else MODEL_OUTPUTS[:1]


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


def _as_inputs(graph: GraphArrays) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    return (
        torch.from_numpy(graph.x),
        torch.from_numpy(graph.edge_index),
        torch.from_numpy(graph.edge_type),
        torch.from_numpy(graph.graph_sizes),
    )


def export_onnx(
    module: nn.Module, example: GraphArrays, path: Path, output_names: list[str]
) -> dict[str, Any]:
    """Export one graph; returns its description for the manifest."""
    nodes, edges, graphs = (torch.export.Dim(n) for n in ("num_nodes", "num_edges", "num_graphs"))
    module.eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        program = torch.onnx.export(
            module,
            _as_inputs(example),
            dynamo=True,
            opset_version=OPSET,
            input_names=INPUTS,
            output_names=output_names,
            dynamic_shapes={
                "x": {0: nodes},
                "edge_index": {1: edges},
                "edge_type": {0: edges},
                "graph_sizes": {0: graphs},
            },
            verbose=False,
        )
    assert program is not None
    program.save(str(path))
    return {"file": path.name, "inputs": INPUTS, "outputs": output_names, "opset": OPSET}


@dataclass(frozen=True)
class ParityReport:
    """How far the ONNX graph is from torch on the same windows."""

    windows: int
    max_abs_diff: float
    argmax_agreement: float
    passed: bool

    def to_dict(self) -> dict[str, Any]:
        return {
            "windows": self.windows,
            "max_abs_diff": self.max_abs_diff,
            "argmax_agreement": self.argmax_agreement,
            "passed": self.passed,
        }


class ParityError(RuntimeError):
    """The exported graph disagrees with torch: it must not be published."""


def check_parity(
    model: GNet,
    onnx_path: Path,
    graphs: Sequence[GraphArrays],
    tolerance: float = 1e-4,
    batch_size: int = 64,
) -> ParityReport:
    """Run torch and onnxruntime on every graph, in batches of varied size."""
    import onnxruntime as ort

    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    reference = ProbabilitiesGraph(model).eval()
    worst, agree, total = 0.0, 0, 0
    # Batches of 1, then batch_size: graph counts and sizes other than the export example's.
    chunks = [graphs[:1], *(graphs[i : i + batch_size] for i in range(1, len(graphs), batch_size))]
    for chunk in (c for c in chunks if len(c)):
        batch = batch_graphs(list(chunk))
        with torch.inference_mode():
            expected = [t.numpy() for t in reference(*_as_inputs(batch))]
        got = session.run(output_names(model), batch.feeds())
        for want, have in zip(expected, got, strict=True):
            worst = max(worst, float(np.max(np.abs(want - have))))
            agree += int(np.sum(want.argmax(axis=1) == have.argmax(axis=1)))
            total += len(want)
    agreement = agree / max(total, 1)
    return ParityReport(
        windows=len(graphs),
        max_abs_diff=worst,
        argmax_agreement=agreement,
        passed=worst <= tolerance and agreement == 1.0,
    )
