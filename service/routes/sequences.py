"""Sequences over ``/v1``: REST steps, and one WebSocket per sequence.

* ``POST /v1/models/{name}/sequences/{sequence_id}`` — ``{"keyframes": [..],
  "start", "end", "state"}`` → the answer for the newest keyframe (both heads,
  ``version``, ``step``, ``state``); ``DELETE`` ends the sequence.
* ``/v1/models/{name}/stream`` (WebSocket) — one connection is one sequence,
  started by its first keyframe: each text message is a keyframe in the
  contract's JSON, or a control message (``{"control": "resume", "state"}``,
  ``{"control": "end"}``); each answer has the REST step's shape; a bad
  message gets ``{"error", "detail"}`` and the connection stays open; closing
  it ends the sequence.

Both are thin: the engine (:mod:`service.sequences.engine`) does the work;
the domain errors it raises are mapped here (REST: the one error shape via
:mod:`service.errors`; WebSocket: the same body as a message).
"""

from __future__ import annotations

import contextlib
import json
import secrets
import time
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from scene_graph import FeaturizationError, Keyframe
from service.assembly import Service
from service.bodies import StepBody, body_doc
from service.deps import AliasQuery, ModelName, StateDep, VersionQuery
from service.errors import ApiError, ErrorBody, ErrorDetail, as_api_error, field_from_loc, responses
from service.failures import InvalidInput, ServiceError
from service.logs import current_request_id
from service.middleware import note_model
from service.routes.predictions import check_limits
from service.runtime import LoadedModel
from service.schemas import SequenceEnded, StepRequest, StepResponse, head_result
from service.sequences.steps import StepAnswer

router = APIRouter(prefix="/v1/models", tags=["sequences"])

SequenceId = Annotated[
    str,
    Path(
        pattern=r"^[A-Za-z0-9._:-]+$",
        max_length=128,
        description="The client's id of the sequence (1–128 of A-Z a-z 0-9 . _ : -).",
    ),
]

STEP_DOC = (
    "Read the sequence's newest keyframe(s) and answer for the last one. `start: true` "
    "begins it (pinned to the version `?version=`/`?alias=` or the default names), or "
    "resumes it from `state`, a token from any earlier answer, on any replica sharing "
    "GNET_SEQUENCE_KEY. Without `start` the sequence must be live: else 409 "
    "`sequence_unknown`, whose message says why (expired, never started, ended). "
    "Steps of one sequence apply in arrival order; a bad keyframe changes nothing. "
    "429 when GNET_MAX_SEQUENCES are live."
)


async def require_served(name: ModelName, state: StateDep) -> None:
    """Declared before the body, as FastAPI orders a body: an unknown model is a 404
    whatever the body."""
    state.registry.served(name)


ServedDep = Annotated[None, Depends(require_served)]


def step_response(answer: StepAnswer) -> StepResponse:
    model = answer.model
    heads = {h: head_result(model.classes[h], p) for h, p in answer.probabilities.items()}
    return StepResponse(
        model=model.name,
        version=model.version,
        sequence_id=answer.sequence_id,
        step=answer.step,
        state=answer.token,
        ended=answer.ended,
        **heads,
    )


@router.post(
    "/{name}/sequences/{sequence_id}",
    summary="One step of a sequence: its newest keyframe(s) in, the answer out",
    description=STEP_DOC,
    responses=responses(404, 409, 413, 422, 429, 503),
    openapi_extra=body_doc(StepRequest),
)
async def step(
    name: ModelName,
    sequence_id: SequenceId,
    state: StateDep,
    _: ServedDep,
    body: StepBody,
    version: VersionQuery = None,
    alias: AliasQuery = None,
) -> StepResponse:
    check_limits(body, state.settings)  # type: ignore[arg-type]
    answer = await state.sequences.step(
        name,
        sequence_id,
        body.keyframes,
        start=body.start,
        end=body.end,
        token=body.state,
        version=version,
        alias=alias,
    )
    note_model(answer.model.name, answer.model.version)
    return step_response(answer)


@router.delete(
    "/{name}/sequences/{sequence_id}",
    summary="End a sequence",
    responses=responses(404, 409, 422),
)
async def end(name: ModelName, sequence_id: SequenceId, state: StateDep) -> SequenceEnded:
    state.registry.served(name)
    model, steps = await state.sequences.end(name, sequence_id)
    note_model(model.name, model.version)
    return SequenceEnded(model=name, version=model.version, sequence_id=sequence_id, step=steps)


# -- WebSocket --------------------------------------------------------------------


def _error_message(error: Exception) -> dict[str, Any]:
    if isinstance(error, ServiceError):
        api = as_api_error(error)
    elif isinstance(error, ApiError):
        api = error
    elif isinstance(error, FeaturizationError):
        api = ApiError(
            422, "invalid_graph", error.message, field=error.field, allowed=error.allowed
        )
    elif isinstance(error, ValidationError):
        first = error.errors(include_url=False)[0]
        message = str(first.get("msg", "invalid")).removeprefix("Value error, ")
        api = ApiError(422, "invalid_request", message, field=field_from_loc(first["loc"]))
    else:
        raise error
    detail = ErrorDetail(
        status=api.status,
        code=api.code,
        message=api.message,
        field=api.field,
        allowed=api.allowed,
        request_id=current_request_id(),
    )
    return ErrorBody(error=api.message, detail=detail).model_dump(mode="json")


class _Stream:
    """One WebSocket connection's sequence."""

    def __init__(self, ws: WebSocket, name: str, version: int | None, alias: str | None) -> None:
        self.ws, self.name, self.version, self.alias = ws, name, version, alias
        self.state: Service = ws.app.state.gnet
        self.sequence_id = f"ws-{secrets.token_hex(12)}"
        self.started = False
        self.model: LoadedModel | None = None

    async def answer(self, text: str) -> tuple[str, dict[str, Any]]:
        """The reply to one message, and the method it was (keyframe, resume, end)."""
        try:
            document = json.loads(text)
        except ValueError as error:
            raise InvalidInput(f"message is not valid JSON: {error}", field="message") from error
        engine = self.state.sequences
        if isinstance(document, dict) and "control" in document:
            control = document["control"]
            if control == "end":
                model, steps = await engine.end(self.name, self.sequence_id)
                reply = SequenceEnded(
                    model=self.name, version=model.version, sequence_id=self.sequence_id, step=steps
                )
                return "end", reply.model_dump(mode="json")
            if control == "resume":
                token = document.get("state")
                if not isinstance(token, str):
                    raise InvalidInput("resume needs a state token string", field="state")
                answer = await engine.resume(self.name, self.sequence_id, token)
                self.started, self.model = True, answer.model
                return "resume", {
                    "model": answer.model.name,
                    "version": answer.model.version,
                    "sequence_id": self.sequence_id,
                    "step": answer.step,
                    "state": answer.token,
                    "resumed": True,
                }
            raise InvalidInput(
                f"unknown control {control!r}", field="control", allowed=["resume", "end"]
            )
        keyframe = Keyframe.model_validate(document)
        limit = self.state.settings.max_nodes
        if len(keyframe.nodes) > limit:
            raise InvalidInput(
                f"{len(keyframe.nodes)} nodes exceed the limit of {limit}",
                code="limit_exceeded",
                field="nodes",
            )
        answer = await engine.step(
            self.name,
            self.sequence_id,
            [keyframe],
            start=not self.started,
            version=self.version,
            alias=self.alias,
        )
        self.started, self.model = True, answer.model
        return "keyframe", step_response(answer).model_dump(mode="json")


@router.websocket("/{name}/stream")
async def stream(
    ws: WebSocket, name: str, version: int | None = None, alias: str | None = None
) -> None:
    """One sequence per connection (see the module docstring)."""
    await ws.accept()
    stream = _Stream(ws, name, version, alias)
    metrics = stream.state.metrics
    try:
        while True:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                break
            # A binary frame is read as UTF-8 JSON too (bad bytes: a JSON error reply).
            text = message.get("text") or (message.get("bytes") or b"").decode("utf-8", "replace")
            started = time.perf_counter()
            method, outcome = "message", "ok"
            try:
                method, reply = await stream.answer(text)
            except (ServiceError, ApiError, FeaturizationError, ValidationError) as error:
                reply = _error_message(error)
                outcome = reply["detail"]["code"]
            await ws.send_text(json.dumps(reply))
            model = stream.model
            if model is not None:
                note_model(model.name, model.version)
            labels = (model.name, str(model.version)) if model else ("", "")
            metrics.messages.labels("websocket", method, *labels, outcome).inc()
            seconds = time.perf_counter() - started
            metrics.message_latency.labels("websocket", method).observe(seconds)
    except WebSocketDisconnect:
        pass
    finally:
        if stream.started:
            with contextlib.suppress(ServiceError):  # already expired or ended
                await stream.state.sequences.end(name, stream.sequence_id)
