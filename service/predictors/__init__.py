"""One predictor per model family, chosen where a version is loaded (:func:`make_predictor`).

``base``      the state a sequence carries, a prepared step, its result, the shared helpers
``windowed``  the paper's GNet (``gnet``): the last W keyframes
``temporal``  a sequence model (``temporal``): a step over a fixed-size state
``chain``     the event-chain model (``chain``): trees over the prefix's event counters
"""

from __future__ import annotations

import onnxruntime as ort

from scene_graph import InputSpec
from scene_graph.chain_spec import ChainSpec
from scene_graph.contract import GraphContract
from service.predictors.base import (
    NonFiniteOutput,
    Predictor,
    PreparedStep,
    Probabilities,
    SequenceState,
    StepResult,
)
from service.predictors.chain import ChainPredictor
from service.predictors.temporal import TemporalPredictor
from service.predictors.windowed import WindowedPredictor

__all__ = [
    "ChainPredictor",
    "NonFiniteOutput",
    "Predictor",
    "PreparedStep",
    "Probabilities",
    "SequenceState",
    "StepResult",
    "TemporalPredictor",
    "WindowedPredictor",
    "make_predictor",
]


def make_predictor(
    family: str,
    session: ort.InferenceSession,
    spec: InputSpec | ChainSpec,
    classes: dict[str, list[str]],
    contract: GraphContract,
    chunk: int,
    where: str,
) -> Predictor:
    """The predictor of ``family``; ``ValueError`` for a family or contract that do not fit."""
    if isinstance(spec, ChainSpec) or family == "chain":
        if family != "chain" or not isinstance(spec, ChainSpec):
            raise ValueError(f"a {family} model with a {type(spec).__name__}")
        if contract.state:
            raise ValueError("a chain model.onnx has no state of its own")
        return ChainPredictor(session, spec, classes, chunk, where)
    if family == "gnet":
        if contract.state:
            raise ValueError(
                f"a gnet model.onnx has no state, but the manifest lists {contract.state}"
            )
        return WindowedPredictor(session, spec, classes, chunk, where)
    if family == "temporal":
        if len(contract.state) != 1:
            raise ValueError(f"a temporal model.onnx needs one state tensor, has {contract.state}")
        return TemporalPredictor(session, spec, classes, contract.state[0], chunk, where)
    raise ValueError(f"unknown model family {family!r} (this service knows gnet, temporal, chain)")
