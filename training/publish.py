"""Export a trained model and publish it to the model store, behind the parity gate.

The version holds ``model.safetensors`` and ``model.json`` (the checkpoint),
``model.onnx`` (both heads), ``encoder.onnx`` (the graph embedding) and the
training report under ``report/``. Nothing is published unless the ONNX graph
matches torch on the whole test split: max |Δp| ≤ 1e-4 and 100 % argmax
agreement, on batches whose sizes differ from the export example.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from model_store import Manifest, ModelStore
from scene_graph import batch_graphs
from training.checkpoint import DESCRIPTION, WEIGHTS, save_checkpoint
from training.experiment import Prepared, RunResult
from training.export import (
    ENCODER_OUTPUTS,
    EncoderGraph,
    ParityError,
    ParityReport,
    ProbabilitiesGraph,
    check_parity,
    export_onnx,
    output_names,
)
from training.provenance import data_fingerprint, git_commit
from training.recipe import Recipe

REPORT_FILES = ("metrics.json", "report.md", "*.png")


def _headline_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """The three figures per split and head (the full report travels in report/)."""
    return {
        split: {
            head: {k: m[k] for k in ("window", "balanced", "demo")} for head, m in heads.items()
        }
        for split, heads in metrics["splits"].items()
    }


def publish_run(
    store: ModelStore,
    name: str,
    data: Prepared,
    result: RunResult,
    recipe: Recipe,
    seed: int,
    data_root: Path,
    report_dir: Path | None = None,
    alias: str | None = None,
    exporter: Callable[..., dict[str, Any]] = export_onnx,
) -> tuple[Manifest, ParityReport]:
    """Export, gate and publish one trained model; return its manifest and parity."""
    model = result.trained.model
    test_graphs = [w.graph for w in data.windows["test"]]
    # A two-graph example: the gate then checks other graph counts and sizes.
    example = batch_graphs(test_graphs[:2])
    with tempfile.TemporaryDirectory(prefix="gnet-export-") as scratch:
        folder = Path(scratch)
        save_checkpoint(folder, model, data.spec, data.classes, {"dataset": data.dataset})
        onnx = {
            "model": exporter(
                ProbabilitiesGraph(model), example, folder / "model.onnx", output_names(model)
            ),
            "encoder": exporter(
                EncoderGraph(model), example, folder / "encoder.onnx", ENCODER_OUTPUTS
            ),
        }
        parity = check_parity(model, folder / "model.onnx", test_graphs)
        if not parity.passed:
            raise ParityError(
                f"ONNX disagrees with torch on the test split (max |Δp| "
                f"{parity.max_abs_diff:.2e}, argmax agreement {100 * parity.argmax_agreement:.2f} "
                "%): not published"
            )
        files = {n: folder / n for n in (WEIGHTS, DESCRIPTION, "model.onnx", "encoder.onnx")}
        if report_dir is not None:
            for pattern in REPORT_FILES:
                for path in sorted(report_dir.glob(pattern)):
                    files[f"report/{path.name}"] = path
        heads = ["recognition", "prediction"][: len(output_names(model))]
        manifest = store.publish(
            name,
            files,
            training={
                "dataset": data.dataset,
                "seed": seed,
                "recipe": recipe.to_dict(),
                "model": model.config.to_dict(),
                "best_epoch": result.trained.best_epoch,
                "seconds": result.trained.seconds,
            },
            data_fingerprint=data_fingerprint(data.dataset, data_root),
            input_spec=data.spec.model_dump(),
            classes={head: list(data.classes) for head in heads},
            metrics={**_headline_metrics(result.metrics), "onnx_parity": parity.to_dict()},
            onnx=onnx,
            git_commit=git_commit(),
        )
    if alias is not None:
        store.set_alias(name, alias, manifest.version)
    return manifest, parity
