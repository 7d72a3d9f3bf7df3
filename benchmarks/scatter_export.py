"""Before/after of the export change: ScatterElements vs row-wise ScatterND, in one run.

The served MANIAC checkpoint is exported twice with the project's exporter:
as it is (scatter-sums as row-wise ``ScatterND``, ``training.export.scatter_add_rows``)
and with the exporter's stock translation (``ScatterElements`` over a broadcast
index, what ``gnet train --publish`` wrote before). Both run under the service's
session options on the same MANIAC test windows at batch 1, 16 and 64; the
ratio is taken in this one process.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
import torch

from benchmarks.common import build_store, cycling, load_inputs, median_seconds, save, table
from model_store import ModelStore
from scene_graph import GraphArrays, batch_graphs
from service.runtime import _session
from training.checkpoint import load_checkpoint
from training.export import ProbabilitiesGraph, export_onnx, output_names

_real_export = torch.onnx.export


def _stock_export(*args: Any, **kwargs: Any) -> Any:
    kwargs.pop("custom_translation_table", None)
    return _real_export(*args, **kwargs)


def main() -> None:
    store = ModelStore(build_store())
    model, _, _ = load_checkpoint(store.load("maniac").path)
    graphs = [w.graph for w in load_inputs().maniac_windows]
    example = batch_graphs(graphs[:2])
    outputs = output_names(model)
    sessions = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("scatter_elements", "scatter_nd"):
            path = Path(tmp) / f"{name}.onnx"
            if name == "scatter_elements":
                with mock.patch.object(torch.onnx, "export", _stock_export):
                    export_onnx(ProbabilitiesGraph(model), example, path, outputs)
            else:
                export_onnx(ProbabilitiesGraph(model), example, path, outputs)
            sessions[name] = _session(path.read_bytes(), threads=1)
    results: dict[str, Any] = {}
    rows = []
    for size in (1, 16, 64):
        batches = [
            batch_graphs(graphs[i : i + size]) for i in range(0, len(graphs) - size + 1, size)
        ]
        a, b = (sessions[n].run(outputs, batches[0].feeds()) for n in sessions)
        assert all(np.allclose(x, y, atol=1e-5) for x, y in zip(a, b, strict=True))
        ms = {}
        for name, session in sessions.items():

            def run(graph: GraphArrays, session: Any = session) -> object:
                return session.run(outputs, graph.feeds())

            call = cycling(run, batches)
            ms[name] = 1000 * median_seconds(call, repeats=max(50, 1500 // size))
        results[f"batch{size}"] = {**ms, "speedup": ms["scatter_elements"] / ms["scatter_nd"]}
        rows.append(
            [
                size,
                f"{ms['scatter_elements']:.3f}",
                f"{ms['scatter_nd']:.3f}",
                f"{ms['scatter_elements'] / ms['scatter_nd']:.1f}×",
            ]
        )
    print(table(["batch", "ScatterElements ms", "row-wise ScatterND ms", "speed-up"], rows))
    save("scatter_export", results)


if __name__ == "__main__":
    main()
