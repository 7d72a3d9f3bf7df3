"""One loaded model version: its manifest, input spec, classes and onnxruntime sessions.

Loading is where a version earns the right to be served: the store verifies
every file against the manifest, each ONNX file is read once into memory and
its sha256 checked again (so the bytes onnxruntime parses are the bytes that
were verified, even if the folder were touched in between), the sessions'
inputs and outputs are checked against the manifest and the input spec, and
a warm-up prediction must give finite probabilities that sum to one. Only
then is a :class:`LoadedModel` handed out. It is immutable, and a request
keeps a reference to it for its whole life, which is what lets a hot reload
swap versions under running requests.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence as SequenceOf
from dataclasses import dataclass, field

import numpy as np
import onnxruntime as ort

from model_store import Manifest, ModelStore, ResolvedVersion
from scene_graph import (
    Edge,
    GraphArrays,
    InputSpec,
    Keyframe,
    Node,
    batch_graphs,
    featurize_window,
)

INPUTS = ("x", "edge_index", "edge_type", "graph_sizes")
HEAD_OUTPUTS = {"recognition": "recognition_probs", "prediction": "prediction_probs"}
EMBEDDING = "embedding"


def in_chunks(graphs: SequenceOf[GraphArrays], size: int) -> list[GraphArrays]:
    """``graphs`` merged ``size`` at a time: the batches of one chunked run."""
    return [batch_graphs(list(graphs[i : i + size])) for i in range(0, len(graphs), size)]


class ModelLoadError(RuntimeError):
    """A version that verified but cannot be served (bad manifest, graph, or warm-up)."""


@dataclass(frozen=True, eq=False)
class LoadedModel:
    """A verified, warmed-up version, ready to run."""

    name: str
    version: int
    manifest: Manifest = field(repr=False)
    spec: InputSpec = field(repr=False)
    classes: dict[str, list[str]] = field(repr=False)
    """Head name → class names, for the heads this model has (recognition first)."""
    session: ort.InferenceSession = field(repr=False)
    encoder: ort.InferenceSession | None = field(repr=False)
    chunk: int = 16
    """Windows per onnxruntime call in :meth:`predict_windows`."""

    @property
    def output_names(self) -> list[str]:
        return [HEAD_OUTPUTS[head] for head in self.classes]

    def run(self, graph: GraphArrays, outputs: list[str] | None = None) -> dict[str, np.ndarray]:
        """Output name → array [B, C], one onnxruntime call for the whole batch."""
        names = outputs or self.output_names
        arrays = self.session.run(names, graph.feeds())
        return dict(zip(names, (np.asarray(a) for a in arrays), strict=True))

    def predict(self, graph: GraphArrays) -> dict[str, np.ndarray]:
        """Head → probabilities [B, C]."""
        out = self.run(graph)
        return {head: out[HEAD_OUTPUTS[head]] for head in self.classes}

    def predict_windows(self, graphs: SequenceOf[GraphArrays]) -> dict[str, np.ndarray]:
        """Head → probabilities [B, C] of B single windows, ``chunk`` windows a call.

        One call per chunk, not one for all: onnxruntime's scatter-add costs more
        per window in a larger call (64 windows: 39 ms in one call, 24 ms in four
        of 16, the same bits; benchmarks/README.md), while a chunk of 16 still
        amortises the per-call overhead.
        """
        parts = [self.predict(graph) for graph in in_chunks(graphs, self.chunk)]
        return {head: np.concatenate([part[head] for part in parts]) for head in self.classes}

    def embed(self, graph: GraphArrays) -> np.ndarray:
        if self.encoder is None:
            raise ModelLoadError(f"{self.name}:{self.version} has no encoder.onnx")
        (embedding,) = self.encoder.run([EMBEDDING], graph.feeds())
        return np.asarray(embedding)


def _verified_bytes(found: ResolvedVersion, relative: str) -> bytes:
    data = found.file(relative).read_bytes()
    entry = found.manifest.files[relative]
    if len(data) != entry.size or hashlib.sha256(data).hexdigest() != entry.sha256:
        raise ModelLoadError(f"{found.name}:{found.version}: {relative} changed after verification")
    return data


def _session(data: bytes, threads: int) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3
    return ort.InferenceSession(data, sess_options=options, providers=["CPUExecutionProvider"])


def _check_session(session: ort.InferenceSession, outputs: list[str], where: str) -> None:
    have_inputs = [i.name for i in session.get_inputs()]
    if sorted(have_inputs) != sorted(INPUTS):
        raise ModelLoadError(f"{where}: inputs {have_inputs}, expected {list(INPUTS)}")
    have_outputs = {o.name for o in session.get_outputs()}
    if missing := [o for o in outputs if o not in have_outputs]:
        raise ModelLoadError(f"{where}: outputs {missing} missing (has {sorted(have_outputs)})")


def manifest_classes(manifest: Manifest) -> dict[str, list[str]]:
    """Head → class names, for the heads ``model.onnx`` outputs (the manifest says which)."""
    onnx = manifest.onnx.get("model") or {}
    outputs = list(onnx.get("outputs") or [HEAD_OUTPUTS["recognition"]])
    by_output = {v: k for k, v in HEAD_OUTPUTS.items()}
    classes: dict[str, list[str]] = {}
    for output in outputs:
        head = by_output.get(output)
        if head is None:
            raise ModelLoadError(f"unknown model output {output!r}")
        if not manifest.classes.get(head):
            raise ModelLoadError(f"manifest lists no classes for the {head} head")
        classes[head] = list(manifest.classes[head])
    if "recognition" not in classes:
        raise ModelLoadError("the model has no recognition head")
    return classes


def warm_up_graph(spec: InputSpec) -> GraphArrays:
    """A small, valid window for this spec: two objects related in each of W keyframes."""
    labels, relation = spec.object_labels, spec.relations[0]
    keyframe = Keyframe(
        nodes=[Node(id=0, label=labels[0]), Node(id=1, label=labels[-1])],
        edges=[Edge(source=0, target=1, relation=relation)],
    )
    return featurize_window([keyframe] * spec.window, spec)


def _warm_up(model: LoadedModel) -> None:
    graph = warm_up_graph(model.spec)
    for head, probs in model.predict(graph).items():
        expected = (1, len(model.classes[head]))
        if probs.shape != expected or not np.all(np.isfinite(probs)):
            raise ModelLoadError(f"warm-up: {head} gave shape {probs.shape}, expected {expected}")
        if abs(float(probs.sum()) - 1.0) > 1e-3:
            raise ModelLoadError(f"warm-up: {head} probabilities sum to {float(probs.sum())}")
    if model.encoder is not None:
        embedding = model.embed(graph)
        if embedding.ndim != 2 or embedding.shape[0] != 1 or not np.all(np.isfinite(embedding)):
            raise ModelLoadError(f"warm-up: embedding of shape {embedding.shape}")


def load_model(
    store: ModelStore, name: str, version: int, threads: int, chunk: int = 16
) -> LoadedModel:
    """Verify, open and warm up one version; raises a ``StoreError`` or ``ModelLoadError``."""
    found = store.load(name, version=version)
    manifest = found.manifest
    where = f"{name}:{version}"
    try:
        spec = InputSpec.model_validate(manifest.input_spec)
        model_onnx = dict(manifest.onnx.get("model") or {"file": "model.onnx"})
        classes = manifest_classes(manifest)
    except (ValueError, ModelLoadError) as error:
        raise ModelLoadError(f"{where}: manifest unusable: {error}") from error
    session = _session(_verified_bytes(found, str(model_onnx.get("file", "model.onnx"))), threads)
    _check_session(session, [HEAD_OUTPUTS[h] for h in classes], f"{where} model")
    encoder = None
    encoder_onnx = manifest.onnx.get("encoder")
    if isinstance(encoder_onnx, dict) and encoder_onnx.get("file"):
        encoder = _session(_verified_bytes(found, str(encoder_onnx["file"])), threads)
        _check_session(encoder, [EMBEDDING], f"{where} encoder")
    model = LoadedModel(name, version, manifest, spec, classes, session, encoder, chunk)
    _warm_up(model)
    return model
