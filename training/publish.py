"""Export a trained model and publish it to the model store, behind the parity gate.

A version holds the checkpoint (``model.safetensors`` + ``model.json``),
``model.onnx``, ``encoder.onnx`` where the model has one, and the training
report under ``report/``; its manifest names the family and every graph's
tensor contract. Nothing is published unless every exported graph matches
torch (:mod:`training.parity`): the windowed GNet's ``model.onnx`` and
``encoder.onnx`` on the whole test split, a temporal model's step on every
step of every test demo.

:func:`publish_exported` is the one way in; :func:`publish_run` fills it for
a GNet, and a temporal model's trainer fills it with :class:`Export` items of
its own (``StepGraph``, ``training.parity.check_steps``).
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel

from model_store import Manifest, Store
from scene_graph import GraphArrays, InputSpec, Sequence, batch_graphs
from scene_graph.contract import STATE_INPUT, GraphContract, encoder_contract, model_contract
from training.data.dataset import Dataset
from training.data.step_windows import step_windows
from training.export import (
    OPSET,
    EncoderGraph,
    ProbabilitiesGraph,
    StepGraph,
    WindowEncoderGraph,
    export_onnx,
    gnet_contracts,
)
from training.model.gnet import GNet
from training.model.temporal import TemporalGNet
from training.parity import ParityError, ParityReport, check_graphs, check_steps
from training.provenance import data_fingerprint, git_commit

REPORT_FILES = ("metrics.json", "report.md", "*.png")
Exporter = Callable[[Any, Any, Path, GraphContract], dict[str, Any]]


@dataclass(frozen=True)
class Export:
    """One graph to export under ``contract`` and the gate it must pass."""

    key: str
    """Its entry in ``manifest.onnx`` (``model``, ``encoder``)."""
    module: Any
    """What ``exporter`` writes: a torch module, or a chain model's forests."""
    example: GraphArrays | dict[str, Any]
    contract: GraphContract
    check: Callable[[Path], ParityReport]


def headline_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The headline figures per split and head (the full report travels in report/)."""
    keys = ("window", "balanced", "demo", "window_balanced", "demo_balanced", "early")
    return {
        split: {head: {k: m[k] for k in keys if k in m} for head, m in heads.items()}
        for split, heads in metrics["splits"].items()
    }


def publish_exported(
    store: Store,
    name: str,
    *,
    family: str,
    spec: BaseModel,
    classes: dict[str, list[str]],
    exports: list[Export],
    write_checkpoint: Callable[[Path], None],
    training: Mapping[str, Any],
    metrics: Mapping[str, Any],
    dataset: str | Dataset,
    data_root: Path,
    report_dir: Path | None = None,
    alias: str | None = None,
    exporter: Exporter = export_onnx,
) -> tuple[Manifest, dict[str, ParityReport]]:
    """Export every graph, gate each, then publish; ``ParityError`` and nothing published if any
    graph disagrees with torch.

    A sequence ``dataset`` is recorded in ``training.data`` (name, content hash, sequences per
    action and per split), its hash as the manifest's ``data_fingerprint``.
    """
    with tempfile.TemporaryDirectory(prefix="gnet-export-") as scratch:
        folder = Path(scratch)
        write_checkpoint(folder)
        files = {p.name: p for p in sorted(folder.iterdir())}
        onnx: dict[str, Any] = {}
        parity: dict[str, ParityReport] = {}
        for item in exports:
            path = folder / item.contract.file
            onnx[item.key] = exporter(item.module, item.example, path, item.contract)
            parity[item.key] = report = item.check(path)
            if not report.passed:
                raise ParityError(
                    f"{item.contract.file} disagrees with torch (max |Δp| "
                    f"{report.max_abs_diff:.2e}, argmax agreement "
                    f"{100 * report.argmax_agreement:.2f} % over {report.windows} rows): "
                    "not published"
                )
            files[path.name] = path
        if report_dir is not None:
            for pattern in REPORT_FILES:
                for found in sorted(report_dir.glob(pattern)):
                    files[f"report/{found.name}"] = found
        gate = {**parity["model"].to_dict(), "graphs": {k: r.to_dict() for k, r in parity.items()}}
        # The dataset is read for its fingerprint only once every graph has passed its gate.
        if isinstance(dataset, Dataset):
            provenance = dataset.provenance()
            training = {**training, "data": provenance}
            fingerprint = provenance["hash"]
        else:
            fingerprint = data_fingerprint(dataset, data_root)
        manifest = store.publish(
            name,
            files,
            family=family,
            training=dict(training),
            data_fingerprint=fingerprint,
            input_spec=spec.model_dump(),
            classes=classes,
            metrics={**dict(metrics), "onnx_parity": gate},
            onnx=onnx,
            git_commit=git_commit(),
        )
    if alias is not None:
        store.set_alias(name, alias, manifest.version)
    return manifest, parity


@dataclass(frozen=True)
class Publication:
    """What a family's ``exports(trained, reference)`` gives: everything a version holds
    beyond the report (the one publish adapter, :func:`publish_family`, needs nothing else)."""

    family: str
    spec: BaseModel
    classes: dict[str, list[str]]
    exports: list[Export]
    record: dict[str, Any]
    """The manifest's ``training`` record, less the dataset's name (added here)."""
    checkpoint: Callable[[Path, str], None]
    """Writes the checkpoint files into a folder, given the dataset's name."""
    exporter: Exporter = export_onnx


def publish_family(
    store: Store,
    name: str,
    publication: Publication,
    *,
    dataset: str | Dataset,
    metrics: Mapping[str, Any],
    data_root: Path,
    report_dir: Path | None = None,
    alias: str | None = None,
    exporter: Exporter | None = None,
) -> tuple[Manifest, dict[str, ParityReport]]:
    """Publish any family's model from its :class:`Publication` (``exporter`` replaces the
    family's own: tests plant a wrong one to see the gate refuse)."""
    dataset_name = dataset.name if isinstance(dataset, Dataset) else dataset
    return publish_exported(
        store,
        name,
        family=publication.family,
        spec=publication.spec,
        classes=publication.classes,
        exports=publication.exports,
        write_checkpoint=lambda folder: publication.checkpoint(folder, dataset_name),
        training={"dataset": dataset_name, **publication.record},
        metrics=headline_metrics(metrics),
        dataset=dataset,
        data_root=data_root,
        report_dir=report_dir,
        alias=alias,
        exporter=exporter or publication.exporter,
    )


def gnet_exports(
    model: GNet, spec: InputSpec, classes: list[str], graphs: list[GraphArrays]
) -> list[Export]:
    """A GNet's probabilities (``model.onnx``) and encoder (``encoder.onnx``), each gated on
    ``graphs`` (the test split's windows)."""
    # A two-graph example: the gate then checks other graph counts and sizes.
    example = batch_graphs(graphs[:2])
    model_c, encoder_c = gnet_contracts(model, spec, classes)
    return [
        Export(
            "model",
            ProbabilitiesGraph(model),
            example,
            model_c,
            lambda path: check_graphs(ProbabilitiesGraph(model), path, model_c, graphs),
        ),
        Export(
            "encoder",
            EncoderGraph(model),
            example,
            encoder_c,
            lambda path: check_graphs(EncoderGraph(model), path, encoder_c, graphs),
        ),
    ]


def temporal_exports(
    model: TemporalGNet, spec: InputSpec, classes: list[str], demos: list[Sequence]
) -> list[Export]:
    """A temporal model's step (``model.onnx``) and window encoder (``encoder.onnx``), each
    gated on every step of every one of ``demos`` (the test split's)."""
    size = model.config.state_size
    heads = {"recognition": list(classes), "prediction": list(classes)}
    step_c = model_contract(spec, heads, state_size=size, opset=OPSET)
    encoder_c = encoder_contract(spec, model.config.embedding_channels, opset=OPSET)
    windows = [w for demo in demos for w in step_windows(demo.keyframes, spec)]
    # Two graphs, as for GNet: the export then fixes no graph count.
    example = batch_graphs(windows[:2])
    step_example = {**example.feeds(), STATE_INPUT: np.zeros((2, size), dtype=np.float32)}
    return [
        Export(
            "model",
            StepGraph(model),
            step_example,
            step_c,
            lambda path: check_steps(model, path, step_c, demos, spec),
        ),
        Export(
            "encoder",
            WindowEncoderGraph(model),
            example,
            encoder_c,
            lambda path: check_graphs(WindowEncoderGraph(model), path, encoder_c, windows),
        ),
    ]
