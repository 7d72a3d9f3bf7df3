"""``/v1/models/{name}/predict``, ``/predict/batch`` and ``/embed``: scene graphs in.

A request is validated twice: by the schema (ids unique, edges between
existing nodes) while pydantic parses the raw body (``service/bodies.py``),
then against the model's input spec (labels, relations) by the very
featurization training used. Every
prediction goes through the one predict path, :mod:`service.batching`
(micro-batched with concurrent requests, or a batch of one), whose worker
threads keep onnxruntime off the event loop; a batch runs as onnxruntime
calls of ``GNET_ORT_CHUNK`` windows.
"""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter

from scene_graph import Sequence, featurize_last_window
from service.batching import non_finite
from service.bodies import BatchBody, SequenceBody, body_doc
from service.deps import CallerDep, ModelDep, StateDep
from service.errors import ApiError, responses
from service.runtime import LoadedModel
from service.schemas import (
    BatchRequest,
    BatchResponse,
    EmbedResponse,
    PredictResponse,
)

router = APIRouter(prefix="/v1/models", tags=["predictions"])

WINDOW = (
    "The answer is for the sequence's last keyframe (`keyframes` says how many were read). "
    "A windowed model (family `gnet`, see `GET /v1/models/{name}`) reads the last W "
    "keyframes as one window (W is its `input_spec.window`; fewer are merged as given, the "
    "newest in the last slot); a sequence model (family `temporal`) runs its step over "
    "every keyframe in turn, each step reading the window that ends there. Every keyframe "
    "is validated, also those before the window. Object labels and relations must be in "
    "the model's vocabularies (422 names the value and lists the allowed ones). The "
    "version is chosen by `?version=N` or `?alias=A`; by default `production` if set, "
    "else `latest`."
)
ERRORS = responses(401, 404, 405, 413, 422, 503)


@router.post(
    "/{name}/predict",
    summary="Recognise the current action and predict the next one",
    description=WINDOW,
    responses=ERRORS,
    openapi_extra=body_doc(Sequence),
)
async def predict(
    model: ModelDep, state: StateDep, _: CallerDep, body: SequenceBody
) -> PredictResponse:
    # The data plane's one predict (with its concurrent neighbours, service/batching.py).
    return await state.dataplane.predict(model, body)


@router.post(
    "/{name}/predict/batch",
    summary="Predict for several sequences in one model call",
    description=f"Each instance is a sequence as for `/predict`. {WINDOW} All instances "
    "run on the same version, in onnxruntime calls of GNET_ORT_CHUNK (16) instances; at "
    "most GNET_MAX_BATCH instances.",
    responses=ERRORS,
    openapi_extra=body_doc(BatchRequest),
)
async def predict_batch(
    model: ModelDep, state: StateDep, _: CallerDep, body: BatchBody
) -> BatchResponse:
    return await state.dataplane.predict_batch(model, body)


def _embedding(model: LoadedModel, sequence: Sequence) -> list[float]:
    embedding = model.embed(featurize_last_window(sequence, model.graph_spec))
    if not np.all(np.isfinite(embedding)):
        raise non_finite(model)
    return [float(v) for v in embedding[0]]


@router.post(
    "/{name}/embed",
    summary="The encoder's embedding of the window",
    description=f"{WINDOW} Answers 404 for a model published without encoder.onnx.",
    responses=ERRORS,
    openapi_extra=body_doc(Sequence),
)
async def embed(
    model: ModelDep, state: StateDep, _: CallerDep, body: SequenceBody
) -> EmbedResponse:
    state.limits.keyframes(body.keyframes, per_keyframe=model.keyframe_work)
    if model.encoder is None:
        raise ApiError(
            404, "no_encoder", f"{model.name}:{model.version} was published without an encoder"
        )
    embedding = await state.batcher.call(lambda: _embedding(model, body))
    return EmbedResponse(model=model.name, version=model.version, embedding=embedding)
