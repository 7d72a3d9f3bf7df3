"""The tensor contract of an exported model: each ONNX graph's inputs, outputs and state.

Training writes one :class:`GraphContract` per exported graph into the
manifest (``manifest.onnx["model"]``, ``manifest.onnx["encoder"]``) and the
service reads it back: the runtime checks every onnxruntime session against
it, the v2 metadata lists it, and :meth:`GraphArrays.feeds` names its arrays
by :data:`GRAPH_INPUTS`. The names live here and nowhere else.

Three families of model share the heads' outputs:

* ``gnet``, the paper's windowed GNet: one window in, both heads out;
* ``temporal``, a sequence model whose ``model.onnx`` is one *step*: the
  newest window and the state after the previous keyframe in, both heads and
  the new state out (:class:`StateSpec`, zeros before the first keyframe);
* ``chain``, the event-chain model: ``model.onnx`` is a tree ensemble over
  the event counters of the prefix seen so far (``features`` [B, F],
  :mod:`scene_graph.chain`); its state is the featurization's, kept beside
  the graph, so the graph itself has none.

A manifest written before the contract existed lists input and output names
only; :func:`read_contract` still reads it (as a ``gnet``), so older
versions in a store keep serving.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from scene_graph.spec import InputSpec

FAMILIES = ("gnet", "temporal", "chain")
CHAIN_INPUT = "features"
GRAPH_INPUTS = ("x", "edge_index", "edge_type", "graph_sizes")
HEAD_OUTPUTS = {"recognition": "recognition_probs", "prediction": "prediction_probs"}
EMBEDDING = "embedding"
STATE_INPUT, STATE_OUTPUT = "state", "state_out"
SEGMENT_OUTPUT = "segment"
"""A model answering in segments (``ChainSpec.segments``): beside the heads' probabilities,
each answer's segment as int64 [B, 5] of ``SEGMENT_COLUMNS`` (-1 where no segment ended)."""
SEGMENT_COLUMNS = ("action", "since", "ended_action", "ended_start", "ended_end")
DTYPES = {"float32": np.float32, "int64": np.int64}

Dim = int | str
"""A fixed size, or the name of a dynamic one (``num_nodes``, ``num_edges``, ``num_graphs``)."""


class TensorSpec(BaseModel):
    """Name, dtype and shape of one input or output."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1, max_length=64)
    dtype: Literal["float32", "int64"]
    shape: list[Dim]


class StateSpec(BaseModel):
    """A tensor fed back from one step to the next: ``output`` of step t is ``input`` of t + 1."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    input: str = STATE_INPUT
    output: str = STATE_OUTPUT
    dtype: Literal["float32"] = "float32"
    shape: list[int] = Field(min_length=1, max_length=1, description="Per sequence, e.g. [S].")
    initial: Literal["zeros"] = "zeros"

    def initial_value(self) -> np.ndarray:
        return np.zeros(self.shape, dtype=DTYPES[self.dtype])


class GraphContract(BaseModel):
    """One exported ONNX graph, as the manifest records it."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    file: str
    opset: int | None = None
    inputs: list[TensorSpec]
    outputs: list[TensorSpec]
    state: list[StateSpec] = Field(default_factory=list)

    @property
    def input_names(self) -> list[str]:
        return [t.name for t in self.inputs]

    @property
    def output_names(self) -> list[str]:
        return [t.name for t in self.outputs]

    def to_manifest(self) -> dict[str, Any]:
        return self.model_dump(mode="json")


def graph_inputs(spec: InputSpec) -> list[TensorSpec]:
    """The four arrays of a batch of windows (:class:`~scene_graph.featurize.GraphArrays`)."""
    return [
        TensorSpec(name="x", dtype="float32", shape=["num_nodes", spec.num_node_features]),
        TensorSpec(name="edge_index", dtype="int64", shape=[2, "num_edges"]),
        TensorSpec(name="edge_type", dtype="int64", shape=["num_edges"]),
        TensorSpec(name="graph_sizes", dtype="int64", shape=["num_graphs"]),
    ]


def model_contract(
    spec: InputSpec,
    classes: dict[str, list[str]],
    state_size: int | None = None,
    opset: int | None = None,
    file: str = "model.onnx",
) -> GraphContract:
    """``model.onnx``: both heads' probabilities; with ``state_size``, a temporal step."""
    outputs = [
        TensorSpec(name=HEAD_OUTPUTS[head], dtype="float32", shape=["num_graphs", len(names)])
        for head, names in classes.items()
    ]
    inputs = graph_inputs(spec)
    state = []
    if state_size is not None:
        inputs.append(
            TensorSpec(name=STATE_INPUT, dtype="float32", shape=["num_graphs", state_size])
        )
        outputs.append(
            TensorSpec(name=STATE_OUTPUT, dtype="float32", shape=["num_graphs", state_size])
        )
        state.append(StateSpec(shape=[state_size]))
    return GraphContract(file=file, opset=opset, inputs=inputs, outputs=outputs, state=state)


def chain_contract(
    num_features: int, classes: dict[str, list[str]], file: str = "model.onnx"
) -> GraphContract:
    """A ``chain`` model.onnx: event features [B, F] in, both heads' probabilities out."""
    return GraphContract(
        file=file,
        inputs=[TensorSpec(name=CHAIN_INPUT, dtype="float32", shape=["num_graphs", num_features])],
        outputs=[
            TensorSpec(name=HEAD_OUTPUTS[head], dtype="float32", shape=["num_graphs", len(names)])
            for head, names in classes.items()
        ],
    )


def encoder_contract(
    spec: InputSpec, latent: int, opset: int | None = None, file: str = "encoder.onnx"
) -> GraphContract:
    """``encoder.onnx``: one embedding per window."""
    return GraphContract(
        file=file,
        opset=opset,
        inputs=graph_inputs(spec),
        outputs=[TensorSpec(name=EMBEDDING, dtype="float32", shape=["num_graphs", latent])],
    )


def read_contract(entry: dict[str, Any], spec: InputSpec, default_file: str) -> GraphContract:
    """A manifest's ``onnx`` entry as a contract; names-only entries (older manifests) too.

    Raises ``ValueError`` naming what is wrong.
    """
    inputs = entry.get("inputs") or list(GRAPH_INPUTS)
    if all(isinstance(i, str) for i in inputs):  # written before the contract: names only
        by_name = {t.name: t for t in graph_inputs(spec)}
        if unknown := [i for i in inputs if i not in by_name]:
            raise ValueError(f"unknown input(s) {unknown} in a names-only onnx entry")
        outputs = entry.get("outputs") or [HEAD_OUTPUTS["recognition"]]
        if not all(isinstance(o, str) for o in outputs):
            raise ValueError(f"onnx outputs {outputs!r} mix names and tensor specs")
        return GraphContract(
            file=str(entry.get("file", default_file)),
            opset=entry.get("opset"),
            inputs=[by_name[i] for i in inputs],
            outputs=[
                TensorSpec(name=o, dtype="float32", shape=["num_graphs", -1]) for o in outputs
            ],
        )
    return GraphContract.model_validate({"file": default_file, **entry})
