"""A chain model's forests as one ONNX graph, and the parity gate over every prefix.

skl2onnx writes each forest as an ``ai.onnx.ml`` TreeEnsembleClassifier; its
``probabilities`` become the contract's head outputs (one forest serves both
heads when they share it). The gate runs the graph with onnxruntime beside
sklearn on the features after every keyframe of every given demo, one row at
a time and in batches, and passes only if no probability moves by more than
``tolerance`` and every argmax agrees (up to exact ties).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnx import helper

from scene_graph.contract import CHAIN_INPUT, HEAD_OUTPUTS, GraphContract
from training.families.chain_model import FLOOR, ChainForests
from training.parity import ParityReport, session_of

ML_OPSET = 3
OPSET = 17


def _forest_graph(
    forest: Any, num_features: int, prefix: str, source: str = CHAIN_INPUT
) -> onnx.GraphProto:
    """The forest as nodes reading ``source`` [N, num_features], every name ``prefix``ed."""
    from skl2onnx import to_onnx
    from skl2onnx.common.data_types import FloatTensorType

    model = to_onnx(
        forest,
        initial_types=[(CHAIN_INPUT, FloatTensorType([None, num_features]))],
        options={id(forest): {"zipmap": False}},
        target_opset={"": OPSET, "ai.onnx.ml": ML_OPSET},
    )
    graph = model.graph
    renamed = {out.name: f"{prefix}{out.name}" for out in graph.output}
    for node in graph.node:
        node.name = f"{prefix}{node.name}"
        node.output[:] = [renamed.get(o, f"{prefix}{o}") for o in node.output]
        node.input[:] = [source if i == CHAIN_INPUT else f"{prefix}{i}" for i in node.input]
    for initializer in graph.initializer:
        initializer.name = f"{prefix}{initializer.name}"
    return graph


def export_forests(forests: ChainForests, path: Path, contract: GraphContract) -> dict[str, Any]:
    """Write ``model.onnx``; returns the contract's manifest entry."""
    (features,) = contract.inputs
    num_features = int(features.shape[1])
    nodes: list[onnx.NodeProto] = []
    initializers: list[onnx.TensorProto] = []
    converted: dict[int, str] = {}
    split = num_features if forests.segment is None else int(forests.stream_features or 0)
    source = CHAIN_INPUT
    if forests.segment is not None:
        source = "stream_features"
        nodes += _columns(CHAIN_INPUT, source, 0, split, initializers)
        nodes += _columns(CHAIN_INPUT, "segment_features", split, num_features, initializers)
        graph = _forest_graph(forests.segment, num_features - split, "segment_", "segment_features")
        nodes += list(graph.node)
        initializers += list(graph.initializer)
    for head, forest in forests.forests.items():
        if id(forest) not in converted:
            prefix = f"{head}_"
            graph = _forest_graph(forest, split, prefix, source)
            nodes += list(graph.node)
            initializers += list(graph.initializer)
            converted[id(forest)] = f"{prefix}probabilities"
        answer = converted[id(forest)]
        if head == "recognition" and forests.segment is not None:
            nodes += _product(
                "segment_probabilities", answer, forests.stream_weight, "recognition_product"
            )
            nodes[-1].output[:] = [HEAD_OUTPUTS[head]]
            continue
        nodes.append(helper.make_node("Identity", [answer], [HEAD_OUTPUTS[head]]))
    outputs = [
        helper.make_tensor_value_info(t.name, onnx.TensorProto.FLOAT, [None, t.shape[1]])
        for t in contract.outputs
    ]
    graph = helper.make_graph(
        nodes,
        "chain",
        [helper.make_tensor_value_info(CHAIN_INPUT, onnx.TensorProto.FLOAT, [None, num_features])],
        outputs,
        initializer=initializers,
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET), helper.make_opsetid("ai.onnx.ml", ML_OPSET)],
        producer_name="gnet",
    )
    onnx.checker.check_model(model)
    path.write_bytes(model.SerializeToString())
    return {**contract.to_manifest(), "opset": OPSET}


def _columns(
    source: str, out: str, start: int, stop: int, initializers: list[onnx.TensorProto]
) -> list[onnx.NodeProto]:
    """``out = source[:, start:stop]``."""
    bounds = [(f"{out}_{k}", [v]) for k, v in (("start", start), ("stop", stop), ("axis", 1))]
    for name, value in bounds:
        initializers.append(helper.make_tensor(name, onnx.TensorProto.INT64, [1], value))
    return [helper.make_node("Slice", [source, *(name for name, _ in bounds)], [out])]


def _product(first: str, second: str, weight: float, prefix: str) -> list[onnx.NodeProto]:
    """Nodes of ``chain_model.product``: softmax(log p̃_first + weight · log p̃_second); the
    last node's output is the answer (its caller names it)."""

    def constant(name: str, value: float) -> onnx.NodeProto:
        tensor = helper.make_tensor(f"{prefix}_{name}", onnx.TensorProto.FLOAT, [], [value])
        return helper.make_node("Constant", [], [f"{prefix}_{name}"], value=tensor)

    p = prefix
    nodes = [constant("keep", 1 - FLOOR), constant("floor", FLOOR), constant("weight", weight)]
    for side, name in (("a", first), ("b", second)):
        nodes += [
            helper.make_node("Mul", [name, f"{p}_keep"], [f"{p}_{side}_kept"]),
            helper.make_node("Add", [f"{p}_{side}_kept", f"{p}_floor"], [f"{p}_{side}_read"]),
            helper.make_node("Log", [f"{p}_{side}_read"], [f"{p}_{side}_log"]),
        ]
    nodes += [
        helper.make_node("Mul", [f"{p}_b_log", f"{p}_weight"], [f"{p}_b_weighted"]),
        helper.make_node("Add", [f"{p}_a_log", f"{p}_b_weighted"], [f"{p}_log"]),
        helper.make_node("Softmax", [f"{p}_log"], [f"{p}_out"], axis=1),
    ]
    return nodes


def check_prefixes(
    forests: ChainForests,
    path: Path,
    contract: GraphContract,
    rows: Sequence[np.ndarray],
    tolerance: float = 1e-5,
    batch_size: int = 64,
) -> ParityReport:
    """``rows[i]``: the features after every keyframe of one demo ([T, F])."""
    session = session_of(path)
    names = contract.output_names
    every = np.concatenate(rows).astype(np.float32)
    batches = [every[i : i + 1] for i in range(len(every))]
    batches += [every[i : i + batch_size] for i in range(0, len(every), batch_size)]
    worst, agree, total = 0.0, 0, 0
    heads = {HEAD_OUTPUTS[h]: h for h in forests.forests}
    for x in batches:
        want = forests.predict_proba(x)
        for name, have in zip(names, session.run(names, {CHAIN_INPUT: x}), strict=True):
            expected = want[heads[name]]
            worst = max(worst, float(np.max(np.abs(expected - have))))
            # Trees vote, so two classes can tie exactly; onnxruntime's float32 sums may then
            # break the tie the other way, which is agreement within the tolerance.
            chosen = expected[np.arange(len(x)), have.argmax(axis=1)]
            agree += int(np.sum(chosen >= expected.max(axis=1) - tolerance))
            total += len(x)
    agreement = agree / total if total else 1.0
    return ParityReport(len(every), worst, agreement, worst <= tolerance and agreement == 1.0)
