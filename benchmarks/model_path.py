"""Model path: PyG eager vs PyG batched vs the service's own path, on real MANIAC windows.

Two networks, each run both ways on the very same inputs:

* ``served``: the MANIAC model of the benchmark store (default recipe), as
  published — torch from its ``model.safetensors``, the service from its
  ``model.onnx`` through ``service.runtime.load_model``;
* ``paper``: the paper's network (``--preset paper``: 672/336/42 widths,
  Set2Set with 12 steps × 12 LSTM layers, untyped edges), freshly built and
  exported with the project's exporter (latency does not depend on weights).

Every figure includes featurization (``featurize_last_window`` of the request's
keyframes), as the service pays it per request; the featurization alone is also
reported. PyG runs under ``torch.inference_mode`` with 1 and with 2 torch
threads and the faster is the baseline; onnxruntime uses the service's
session options (``GNET_ORT_THREADS`` default 1). Medians over many calls.
"""

from __future__ import annotations

import argparse
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmarks.common import build_store, cycling, load_inputs, median_seconds, save, table
from model_store import ModelStore
from scene_graph import InputSpec, Sequence, batch_graphs, featurize_last_window
from service.runtime import _session, in_chunks, load_model
from service.settings import Settings
from training.batching import to_tensors
from training.checkpoint import load_checkpoint
from training.data.maniac import ACTIONS, maniac_spec
from training.export import ProbabilitiesGraph, export_onnx, gnet_contracts
from training.model import GNet
from training.recipe import recipe_for
from training.train import build_model

BATCHES = (1, 16, 64)
CHUNK = int(Settings.model_fields["ort_chunk"].default)


def _torch_path(model: GNet, spec: InputSpec) -> Callable[[list[Sequence]], Any]:
    @torch.inference_mode()
    def run(sequences: list[Sequence]) -> Any:
        graph = batch_graphs([featurize_last_window(s, spec) for s in sequences])
        return model(*to_tensors(graph))

    return run


def _onnx_path(
    session: Any, spec: InputSpec, outputs: list[str]
) -> Callable[[list[Sequence]], Any]:
    """The service's own path: featurize, then onnxruntime calls of GNET_ORT_CHUNK
    windows (as ``LoadedModel.predict_windows``)."""

    def run(sequences: list[Sequence]) -> Any:
        graphs = [featurize_last_window(s, spec) for s in sequences]
        return [session.run(outputs, graph.feeds()) for graph in in_chunks(graphs, CHUNK)]

    return run


def _paper_network(folder: Path, examples: list[Sequence]) -> tuple[GNet, InputSpec, Any]:
    recipe = recipe_for("maniac", "paper")
    spec = maniac_spec(
        temporal_edges=recipe.temporal_edges,
        position_features=recipe.position_features,
        relation_changes=recipe.relation_changes,
    )
    torch.manual_seed(0)
    model = build_model(recipe, spec, list(ACTIONS), heads=2).eval()
    path = folder / "paper.onnx"
    # Two graphs, as the publisher exports: a one-graph example would fix the batch size.
    example = batch_graphs([featurize_last_window(s, spec) for s in examples[:2]])
    contract, _ = gnet_contracts(model, spec, list(ACTIONS))
    export_onnx(ProbabilitiesGraph(model), example, path, contract)
    return model, spec, _session(path.read_bytes(), threads=1)


def measure(
    name: str,
    paths: dict[str, Callable[[list[Sequence]], Any]],
    sequences: list[Sequence],
    reps: int,
) -> dict[str, dict[str, float]]:
    """Per path and batch size: median seconds per call and graphs per second."""
    figures: dict[str, dict[str, float]] = {}
    for label, run in paths.items():
        threads = label.split("@")[-1] if "@" in label else None
        if threads:
            torch.set_num_threads(int(threads))
        for size in BATCHES:
            chunks = [sequences[i : i + size] for i in range(0, len(sequences) - size + 1, size)]
            call = cycling(run, chunks)

            count = max(30, reps // size) if size > 1 else reps
            seconds = median_seconds(call, repeats=count, warmup=min(30, count))
            figures[f"{label}/batch{size}"] = {
                "ms_per_call": 1000 * seconds,
                "graphs_per_s": size / seconds,
            }
            print(f"  {name} {label} batch {size}: {1000 * seconds:.3f} ms", flush=True)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=1500, help="calls per figure at batch 1")
    args = parser.parse_args()
    store = ModelStore(build_store())
    inputs = load_inputs()
    sequences = [Sequence.model_validate(b) for b in inputs.maniac_bodies]
    served_dir = store.load("maniac").file("model.onnx").parent
    eager, spec, _ = load_checkpoint(served_dir)
    served = load_model(store, "maniac", store.load("maniac").version, threads=1)
    # The torch and service paths must agree before their speeds mean anything.
    got = served.predict_windows([featurize_last_window(s, spec) for s in sequences[:64]])
    with torch.inference_mode():
        want = eager(*to_tensors(batch_graphs([w.graph for w in inputs.maniac_windows[:64]])))
    assert np.allclose(got["recognition"], want.recognition.exp().numpy(), atol=1e-4)

    featurize = median_seconds(
        cycling(lambda chunk: featurize_last_window(chunk[0], spec), [[s] for s in sequences]),
        repeats=args.reps,
    )
    nodes = [w.graph.num_nodes for w in inputs.maniac_windows]
    results: dict[str, Any] = {
        "inputs": {
            "maniac_test_windows": len(sequences),
            "nodes_per_window_median": float(np.median(nodes)),
            "nodes_per_window_max": int(np.max(nodes)),
        },
        "featurize_ms_per_window": 1000 * featurize,
        "torch_threads_available": torch.get_num_threads(),
    }
    with tempfile.TemporaryDirectory() as tmp:
        paper, paper_spec, paper_session = _paper_network(Path(tmp), sequences)
        networks = {
            "served": {
                "pyg@1": _torch_path(eager, spec),
                "pyg@2": _torch_path(eager, spec),
                "service": _onnx_path(served.session, spec, served.output_names),
            },
            "paper": {
                "pyg@1": _torch_path(paper, paper_spec),
                "pyg@2": _torch_path(paper, paper_spec),
                "service": _onnx_path(paper_session, paper_spec, served.output_names),
            },
        }
        for name, paths in networks.items():
            reps = args.reps if name == "served" else max(200, args.reps // 5)
            results[name] = measure(name, paths, sequences, reps)
    rows, summary = [], {}
    for name in networks:
        fig = results[name]
        best = {
            size: min(fig[f"pyg@{t}/batch{size}"]["ms_per_call"] for t in (1, 2))
            for size in BATCHES
        }
        service = {size: fig[f"service/batch{size}"]["ms_per_call"] for size in BATCHES}
        summary[name] = {
            "eager_ms_per_window": best[1],
            "service_ms_per_window": service[1],
            "speedup_per_window": best[1] / service[1],
            **{f"pyg_batched_graphs_per_s_b{s}": s / best[s] * 1000 for s in BATCHES[1:]},
            **{f"service_graphs_per_s_b{s}": s / service[s] * 1000 for s in BATCHES},
        }
        for size in BATCHES:
            rows.append(
                [
                    name,
                    size,
                    f"{best[size]:.3f}",
                    f"{service[size]:.3f}",
                    f"{size / best[size] * 1000:,.0f}",
                    f"{size / service[size] * 1000:,.0f}",
                    f"{best[size] / service[size]:.1f}×",
                ]
            )
    results["summary"] = summary
    print(f"featurization: {1000 * featurize:.3f} ms per window (median)")
    print(
        table(
            [
                "network",
                "batch",
                "PyG ms/call",
                "service ms/call",
                "PyG graphs/s",
                "service graphs/s",
                "service speed-up",
            ],
            rows,
        )
    )
    save("model_path", results)


if __name__ == "__main__":
    main()
