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

from collections.abc import Sequence as SequenceOf
from dataclasses import dataclass, field

import numpy as np
import onnxruntime as ort

from model_store import Manifest, ResolvedVersion, Store
from scene_graph import (
    Edge,
    GraphArrays,
    InputSpec,
    Keyframe,
    Node,
    Sequence,
    batch_graphs,
    featurize_window,
)
from scene_graph.chain_spec import ChainSpec, parse_spec
from scene_graph.contract import (
    EMBEDDING,
    HEAD_OUTPUTS,
    SEGMENT_COLUMNS,
    SEGMENT_OUTPUT,
    GraphContract,
    read_contract,
)
from service.predictors import Predictor, WindowedPredictor, make_predictor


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
    spec: InputSpec | ChainSpec = field(repr=False)
    classes: dict[str, list[str]] = field(repr=False)
    """Head name → class names, for the heads this model has (recognition first)."""
    session: ort.InferenceSession = field(repr=False)
    encoder: ort.InferenceSession | None = field(repr=False)
    contract: GraphContract = field(repr=False)
    """``model.onnx``'s inputs, outputs and state, as the manifest records them."""
    predictor: Predictor = field(repr=False)
    """How this version's family answers a sequence, or one keyframe at a time."""
    chunk: int = 16
    """Windows per onnxruntime call in :meth:`predict_windows`."""

    @property
    def family(self) -> str:
        return self.predictor.family

    @property
    def keyframe_work(self) -> int:
        """Work units one keyframe costs this version (its predictor declares it)."""
        return self.predictor.keyframe_work

    @property
    def max_keyframe_nodes(self) -> int | None:
        """The most nodes a keyframe may hold for this version (None: no bound of its own)."""
        return self.predictor.max_keyframe_nodes

    @property
    def graph_spec(self) -> InputSpec:
        """The spec of a graph family (gnet, temporal); TypeError for a chain model."""
        if not isinstance(self.spec, InputSpec):
            raise TypeError(f"{self.name}:{self.version} is a {self.family} model, not a graph one")
        return self.spec

    @property
    def output_names(self) -> list[str]:
        return self.contract.output_names

    def run(
        self, feeds: dict[str, np.ndarray], outputs: list[str] | None = None
    ) -> dict[str, np.ndarray]:
        """Output name → array, one onnxruntime call on the graph's own tensors (v2)."""
        names = outputs or self.output_names
        arrays = self.session.run(names, feeds)
        return dict(zip(names, (np.asarray(a) for a in arrays), strict=True))

    def predict_windows(
        self, graphs: SequenceOf[GraphArrays], check: bool = True
    ) -> dict[str, np.ndarray]:
        """Head → probabilities [B, C] of B single windows (a windowed model only)."""
        if not isinstance(self.predictor, WindowedPredictor):
            raise TypeError(f"{self.name}:{self.version} is a {self.family} model, not windowed")
        return self.predictor.predict_windows(graphs, check)

    def predict_sequences(
        self, sequences: SequenceOf[Sequence], batch: bool = False
    ) -> dict[str, np.ndarray]:
        """Head → probabilities [B, C], the answer after each sequence's last keyframe."""
        return self.predictor.predict_sequences(sequences, batch)

    def embed(self, graph: GraphArrays) -> np.ndarray:
        if self.encoder is None:
            raise ModelLoadError(f"{self.name}:{self.version} has no encoder.onnx")
        (embedding,) = self.encoder.run([EMBEDDING], graph.feeds())
        return np.asarray(embedding)


def _verified_bytes(store: Store, found: ResolvedVersion, relative: str) -> bytes:
    """The file's bytes, hashed as they are read: the bytes parsed are the bytes verified."""
    return store.read_bytes(found, relative)


def _session(data: bytes, threads: int) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3
    return ort.InferenceSession(data, sess_options=options, providers=["CPUExecutionProvider"])


_ORT_TYPES = {"float32": "tensor(float)", "int64": "tensor(int64)"}


def _check_session(session: ort.InferenceSession, contract: GraphContract, where: str) -> None:
    """The session's inputs are exactly the contract's (names and dtypes); its outputs cover it."""
    have = {i.name: i.type for i in session.get_inputs()}
    want = {t.name: _ORT_TYPES[t.dtype] for t in contract.inputs}
    if have != want:
        raise ModelLoadError(f"{where}: inputs {have}, the manifest says {want}")
    have_outputs = {o.name for o in session.get_outputs()}
    if missing := [o for o in contract.output_names if o not in have_outputs]:
        raise ModelLoadError(f"{where}: outputs {missing} missing (has {sorted(have_outputs)})")


def manifest_classes(manifest: Manifest, contract: GraphContract) -> dict[str, list[str]]:
    """Head → class names, for the heads ``model.onnx`` outputs (the contract says which)."""
    by_output = {v: k for k, v in HEAD_OUTPUTS.items()}
    state_outputs = {s.output for s in contract.state}
    classes: dict[str, list[str]] = {}
    for output in contract.output_names:
        if output in state_outputs:
            continue
        head = by_output.get(output)
        if head is None:
            raise ModelLoadError(f"unknown model output {output!r}")
        if not manifest.classes.get(head):
            raise ModelLoadError(f"manifest lists no classes for the {head} head")
        classes[head] = list(manifest.classes[head])
    if "recognition" not in classes:
        raise ModelLoadError("the model has no recognition head")
    return classes


def model_contracts(
    manifest: Manifest,
) -> tuple[InputSpec | ChainSpec, GraphContract, GraphContract | None, dict[str, list[str]]]:
    """The spec, ``model.onnx``'s and ``encoder.onnx``'s contracts, and the heads' classes."""
    where = f"{manifest.name}:{manifest.version}"
    try:
        spec = parse_spec(manifest.family, manifest.input_spec)
        entry = dict(manifest.onnx.get("model") or {})
        if isinstance(spec, ChainSpec):
            contract = GraphContract.model_validate({"file": "model.onnx", **entry})
        else:
            contract = read_contract(entry, spec, "model.onnx")
        encoder_entry = manifest.onnx.get("encoder")
        encoder = None
        if isinstance(encoder_entry, dict) and encoder_entry.get("file"):
            if isinstance(spec, ChainSpec):
                raise ValueError("a chain model has no encoder")
            encoder = read_contract(encoder_entry, spec, "encoder.onnx")
        classes = manifest_classes(manifest, contract)
    except (ValueError, ModelLoadError) as error:
        raise ModelLoadError(f"{where}: manifest unusable: {error}") from error
    return spec, contract, encoder, classes


def warm_up_sequence(spec: InputSpec | ChainSpec) -> Sequence:
    """A small, valid sequence for this spec: two objects related in each of W keyframes."""
    labels, relation = spec.object_labels, spec.relations[0]
    keyframe = Keyframe(
        nodes=[Node(id=0, label=labels[0]), Node(id=1, label=labels[-1])],
        edges=[Edge(source=0, target=1, relation=relation)],
    )
    return Sequence(keyframes=[keyframe] * (spec.window if isinstance(spec, InputSpec) else 2))


def warm_up_graph(spec: InputSpec | ChainSpec) -> GraphArrays:
    """The window of :func:`warm_up_sequence` (a graph family's)."""
    if not isinstance(spec, InputSpec):
        raise ModelLoadError("a chain model has no graph to warm up")
    return featurize_window(warm_up_sequence(spec).keyframes, spec)


def _warm_up(model: LoadedModel) -> None:
    sequence = warm_up_sequence(model.spec)
    answer = model.predict_sequences([sequence])
    segment = answer.pop(SEGMENT_OUTPUT, None)
    if (segment is not None) != (model.predictor.segments is not None):
        raise ModelLoadError(
            f"warm-up: segment output {'given' if segment is not None else 'missing'}"
        )
    if segment is not None and segment.shape != (1, len(SEGMENT_COLUMNS)):
        raise ModelLoadError(f"warm-up: segment gave shape {segment.shape}")
    for head, probs in answer.items():
        expected = (1, len(model.classes[head]))
        if probs.shape != expected or not np.all(np.isfinite(probs)):
            raise ModelLoadError(f"warm-up: {head} gave shape {probs.shape}, expected {expected}")
        if abs(float(probs.sum()) - 1.0) > 1e-3:
            raise ModelLoadError(f"warm-up: {head} probabilities sum to {float(probs.sum())}")
    if model.encoder is not None:
        embedding = model.embed(warm_up_graph(model.spec))
        if embedding.ndim != 2 or embedding.shape[0] != 1 or not np.all(np.isfinite(embedding)):
            raise ModelLoadError(f"warm-up: embedding of shape {embedding.shape}")


def load_model(store: Store, name: str, version: int, threads: int, chunk: int = 16) -> LoadedModel:
    """Verify, open and warm up one version; raises a ``StoreError`` or ``ModelLoadError``."""
    found = store.load(name, version=version)
    manifest = found.manifest
    where = f"{name}:{version}"
    spec, contract, encoder_contract, classes = model_contracts(manifest)
    session = _session(_verified_bytes(store, found, contract.file), threads)
    _check_session(session, contract, f"{where} model")
    encoder = None
    if encoder_contract is not None:
        encoder = _session(_verified_bytes(store, found, encoder_contract.file), threads)
        _check_session(encoder, encoder_contract, f"{where} encoder")
    try:
        predictor = make_predictor(manifest.family, session, spec, classes, contract, chunk, where)
    except ValueError as error:
        raise ModelLoadError(f"{where}: {error}") from error
    model = LoadedModel(
        name, version, manifest, spec, classes, session, encoder, contract, predictor, chunk
    )
    _warm_up(model)
    return model
