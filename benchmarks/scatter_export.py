"""Why scatter-sums stay ``ScatterElements`` in the exported graph: speed vs correctness.

ScatterElements (what the dynamo exporter writes for PyG's ``scatter``) took
74 % of onnxruntime's time on a 64-graph MANIAC batch. Translating
``aten.scatter_add`` to a row-wise ``ScatterND(reduction="add")`` is several
times faster — but onnxruntime's ScatterND add loses updates when it runs
with more than one intra-op thread and indices repeat (every node with two
in-edges), so the project keeps ScatterElements. This script measures both
halves in one run: the speed of the two exports of the served MANIAC
checkpoint at batch 1, 16 and 64 (1 thread, the service's setting), and the
largest run-to-run difference of each with 2 threads on a 64-graph batch.
"""

from __future__ import annotations

import contextlib
import tempfile
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
import torch
from onnxscript import opset18 as op

from benchmarks.common import build_store, cycling, load_inputs, median_seconds, save, table
from model_store import ModelStore
from scene_graph import GraphArrays, batch_graphs
from service.runtime import _session
from training.checkpoint import load_checkpoint
from training.export import ProbabilitiesGraph, export_onnx, gnet_contracts

_real_export = torch.onnx.export


def scatter_add_rows(self: Any, dim: int, index: Any, src: Any) -> Any:
    """``aten.scatter_add`` along rows with PyG's broadcast index, as ScatterND."""
    assert dim == 0
    one = op.Constant(value_ints=[1])
    if len(index.shape) == 1:
        rows = op.Unsqueeze(index, one)  # type: ignore[arg-type]
    else:  # column 0 of the broadcast index, kept 2-D
        rows = op.Slice(index, op.Constant(value_ints=[0]), one, one)  # type: ignore[type-var]
    return op.ScatterND(self, rows, src, reduction="add")


def _row_wise_export(*args: Any, **kwargs: Any) -> Any:
    translations: dict[Any, Any] = {torch.ops.aten.scatter_add.default: scatter_add_rows}
    return _real_export(*args, **kwargs, custom_translation_table=translations)


def _run_to_run_spread(data: bytes, graph: GraphArrays, outputs: list[str]) -> float:
    session = _session(data, threads=2)
    runs = [session.run(outputs, graph.feeds())[0] for _ in range(30)]
    return float(max(np.abs(r - runs[0]).max() for r in runs))


class _RowSum(torch.nn.Module):
    """``index_add`` of edge rows into node rows: the exporter writes ScatterND add."""

    def forward(self, src: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        return src.new_zeros((3 * 2745, src.shape[1])).index_add(0, index, src)


def _scatter_nd_race(folder: Path) -> dict[str, float]:
    """One ScatterND add the size of a 64-window batch's widest scatter (6,472 edges ×
    128 features into 3 × 2,745 rows): max |error| against torch at 1 and 2 threads."""
    rng = np.random.default_rng(0)
    src = rng.standard_normal((6472, 128)).astype(np.float32)
    index = rng.integers(0, 3 * 2745, 6472)
    edges = torch.export.Dim("edges")
    path = folder / "row_sum.onnx"
    program = torch.onnx.export(
        _RowSum(),
        (torch.from_numpy(src), torch.from_numpy(index)),
        dynamo=True,
        dynamic_shapes={"src": {0: edges}, "index": {0: edges}},
        verbose=False,
    )
    assert program is not None
    program.save(str(path))
    want = _RowSum()(torch.from_numpy(src), torch.from_numpy(index)).numpy()
    errors = {}
    for threads in (1, 2):
        session = _session(path.read_bytes(), threads=threads)
        runs = [session.run(None, {"src": src, "index": index})[0] for _ in range(20)]
        errors[f"threads{threads}"] = float(max(np.abs(r - want).max() for r in runs))
    return errors


def main() -> None:
    store = ModelStore(build_store())
    model, spec, classes = load_checkpoint(store.load("maniac").file("model.onnx").parent)
    graphs = [w.graph for w in load_inputs().maniac_windows]
    contract, _ = gnet_contracts(model, spec, classes)
    outputs = contract.output_names
    exports: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("scatter_elements", "scatter_nd"):
            path = Path(tmp) / f"{name}.onnx"
            patch = mock.patch.object(torch.onnx, "export", _row_wise_export)
            with patch if name == "scatter_nd" else contextlib.nullcontext():
                export_onnx(ProbabilitiesGraph(model), batch_graphs(graphs[:2]), path, contract)
            exports[name] = path.read_bytes()
        race = _scatter_nd_race(Path(tmp))
    sessions = {name: _session(data, threads=1) for name, data in exports.items()}
    results: dict[str, Any] = {}
    rows = []
    for size in (1, 16, 64):
        starts = range(0, len(graphs) - size + 1, size)
        batches = [batch_graphs(graphs[i : i + size]) for i in starts]
        ms = {}
        for name, session in sessions.items():

            def run(graph: GraphArrays, session: Any = session) -> object:
                return session.run(outputs, graph.feeds())

            ms[name] = 1000 * median_seconds(cycling(run, batches), repeats=max(50, 1500 // size))
        results[f"batch{size}_ms"] = ms
        rows.append([size, f"{ms['scatter_elements']:.3f}", f"{ms['scatter_nd']:.3f}",
                     f"{ms['scatter_elements'] / ms['scatter_nd']:.1f}×"])  # fmt: skip
    big = batch_graphs(graphs[:64])
    spread = {name: _run_to_run_spread(data, big, outputs) for name, data in exports.items()}
    results["two_thread_run_to_run_max_abs_diff"] = spread
    results["scatter_nd_add_max_abs_error_vs_torch"] = race
    print(table(["batch", "ScatterElements ms", "row-wise ScatterND ms", "speed-up"], rows))
    print(f"2 intra-op threads, 30 runs of one 64-graph batch, max |Δp| between runs: {spread}")
    print(f"one ScatterND add (6,472 × 128), max |error| vs torch over 20 runs: {race}")
    save("scatter_export", results)


if __name__ == "__main__":
    main()
