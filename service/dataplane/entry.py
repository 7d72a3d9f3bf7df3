"""The model work of the data plane, written once for every transport: resolve the model,
hold the request to its limits, run it through the one predict path, answer.

A transport decodes its request, has it admitted (:mod:`service.dataplane.admission`:
a place, and a turn shared fairly by cost), and hands it here; it only encodes what
comes back. The v1 scene-graph routes (``predict``, ``predict/batch``, the bench
``echo``) and v2 infer (REST and gRPC) come through :class:`DataPlane`; the v2
protocol's own parts (tensor decoding, outputs, the sequence extension) are in
:mod:`service.v2`, sequence steps in :mod:`service.sequences.engine`. A model's
per-keyframe cost comes from its predictor (``keyframe_work``): nothing here tests a
family's name.
"""

from __future__ import annotations

from pydantic import BaseModel

from scene_graph import Sequence
from service.batching import MicroBatcher
from service.dataplane.limits import RequestLimits
from service.dataplane.recording import note_model
from service.registry import ModelRegistry
from service.runtime import LoadedModel
from service.schemas import BatchRequest, BatchResponse, PredictResponse, predictions


class EchoResponse(BaseModel):
    model: str
    version: int
    keyframes: int


class DataPlane:
    """Model work over one service's registry, limits and predict path (see the module
    docstring)."""

    def __init__(
        self, registry: ModelRegistry, limits: RequestLimits, batcher: MicroBatcher
    ) -> None:
        self.registry = registry
        self.limits = limits
        self.batcher = batcher

    async def resolve(
        self, name: str, version: int | None = None, alias: str | None = None
    ) -> LoadedModel:
        """The version that answers (``?version=`` / ``?alias=``, else the default), noted
        for the request's access line and metrics."""
        model = await self.registry.get(name, version, alias)
        note_model(model.name, model.version)
        return model

    async def predict(self, model: LoadedModel, body: Sequence) -> PredictResponse:
        """One sequence: the answer after its last keyframe."""
        self.limits.keyframes(body.keyframes, per_keyframe=model.keyframe_work)
        probabilities = await self.batcher.predict_sequences(model, [body], batch=False)
        (result,) = predictions(model, probabilities, [body])
        return PredictResponse(model=model.name, version=model.version, **dict(result))

    async def predict_batch(self, model: LoadedModel, body: BatchRequest) -> BatchResponse:
        """Several sequences in one model call, all on ``model``."""
        self.limits.batch([s.keyframes for s in body.instances], model.keyframe_work)
        probabilities = await self.batcher.predict_sequences(model, body.instances, batch=True)
        results = predictions(model, probabilities, body.instances)
        return BatchResponse(model=model.name, version=model.version, results=results)

    async def echo(self, model: LoadedModel, body: Sequence) -> EchoResponse:
        """``predict`` without the model: the stack's own ceiling, for benchmarks."""
        self.limits.keyframes(body.keyframes)
        return EchoResponse(model=model.name, version=model.version, keyframes=len(body.keyframes))
