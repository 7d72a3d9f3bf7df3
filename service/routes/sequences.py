"""Sequences over ``/v1``: REST steps, and one WebSocket per sequence.

* ``POST /v1/models/{name}/sequences/{sequence_id}`` — ``{"keyframes": [..],
  "start", "end", "state"}`` → the answer for the newest keyframe (both heads,
  ``version``, ``step``, ``state``); ``DELETE`` ends the sequence.
* ``/v1/models/{name}/stream`` (WebSocket) — one connection is one sequence,
  started by its first keyframe: each text message is a keyframe in the
  contract's JSON, or a control message (``{"control": "resume", "state"}``,
  ``{"control": "end"}``); each answer has the REST step's shape; a bad
  message gets ``{"error", "detail"}`` and the connection stays open; closing
  it ends the sequence. A resume adopts the token's sequence id (a token is
  bound to one). The server reads one message at a time and at most
  ``GNET_WS_MAX_QUEUE`` ahead, so a client that sends without reading is
  slowed down by TCP, not queued in memory. A browser's ``Origin`` must be
  the server's own host or in ``GNET_WS_ALLOWED_ORIGINS``; a caller past its
  WebSocket quota, or one without a valid API key, is closed with 1008 and a
  reason naming why.

Both are thin: the engine (:mod:`service.sequences.engine`) does the work, the
data plane (:mod:`service.dataplane`) the limits, callers and admission; the
errors are mapped once, by :func:`service.errors.api_error_of` (REST: the one
error shape; WebSocket: the same body as a message).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import secrets
import time
from collections.abc import MutableMapping
from typing import Annotated, Any
from urllib.parse import urlsplit

from fastapi import APIRouter, Depends, Path, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from scene_graph import FeaturizationError, Keyframe
from service.assembly import Service
from service.bodies import StepBody, body_doc
from service.dataplane.admission import cost_of_bytes
from service.dataplane.callers import KEY_HEADER
from service.dataplane.parsing import parse_json
from service.dataplane.recording import note_model
from service.deps import AliasQuery, CallerDep, ModelName, StateDep, VersionQuery
from service.errors import ApiError, api_error_of, error_body, responses
from service.failures import InvalidInput, ServiceError
from service.fields import invalid_input_of
from service.runtime import LoadedModel
from service.schemas import SequenceEnded, StepRequest, StepResponse
from service.settings import Settings
from service.step_responses import rest_step, step_response

router = APIRouter(prefix="/v1/models", tags=["sequences"])
log = logging.getLogger("gnet.service")
INTERNAL = "internal error; see the server log"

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
    "resumes it from `state`, a token from an earlier answer of this sequence, on any "
    "replica sharing GNET_SEQUENCE_KEY. Without `start` the sequence must be live: else 409 "
    "`sequence_unknown`, whose message says why (expired, never started, ended). "
    "Steps of one sequence apply in arrival order; a bad keyframe changes nothing. "
    "A sequence belongs to its caller (API key, else peer address): another caller's "
    "id of the same name is another sequence. 429 at a sequence cap or quota."
)
WS_POLICY_VIOLATION = 1008


async def require_served(name: ModelName, state: StateDep) -> None:
    """Declared before the body, as FastAPI orders a body: an unknown model is a 404
    whatever the body."""
    state.registry.served(name)


ServedDep = Annotated[None, Depends(require_served)]


@router.post(
    "/{name}/sequences/{sequence_id}",
    summary="One step of a sequence: its newest keyframe(s) in, the answer out",
    description=STEP_DOC,
    responses=responses(401, 404, 409, 413, 422, 429, 503),
    openapi_extra=body_doc(StepRequest),
)
async def step(
    name: ModelName,
    sequence_id: SequenceId,
    state: StateDep,
    _: ServedDep,
    caller: CallerDep,
    body: StepBody,
    version: VersionQuery = None,
    alias: AliasQuery = None,
) -> StepResponse:
    return await rest_step(state, name, sequence_id, body, version, alias, caller)


@router.delete(
    "/{name}/sequences/{sequence_id}",
    summary="End a sequence",
    responses=responses(401, 404, 409, 422),
)
async def end(
    name: ModelName, sequence_id: SequenceId, state: StateDep, caller: CallerDep
) -> SequenceEnded:
    state.registry.served(name)
    model, steps = await state.sequences.end(name, sequence_id, caller)
    note_model(model.name, model.version)
    return SequenceEnded(model=name, version=model.version, sequence_id=sequence_id, step=steps)


# -- WebSocket --------------------------------------------------------------------


def origin_allowed(origin: str | None, host: str | None, settings: Settings) -> bool:
    """No Origin (not a browser), the server's own host, or a listed origin."""
    if origin is None:
        return True
    allowed = settings.ws_allowed_origins
    if "*" in allowed or origin.rstrip("/") in (o.rstrip("/") for o in allowed):
        return True
    # The host name, not the port: a proxy may forward Host without it (nginx's $host).
    return host is not None and urlsplit(origin).hostname == urlsplit(f"//{host}").hostname


class _Stream:
    """One WebSocket connection's sequence."""

    def __init__(
        self, ws: WebSocket, name: str, version: int | None, alias: str | None, caller: str
    ) -> None:
        self.ws, self.name, self.version, self.alias = ws, name, version, alias
        self.caller = caller
        self.state: Service = ws.app.state.gnet
        self.sequence_id = f"ws-{secrets.token_hex(12)}"
        self.started = False
        self.model: LoadedModel | None = None

    async def answer(self, text: str) -> tuple[str, dict[str, Any]]:
        """The reply to one message, and the method it was (keyframe, resume, end)."""
        document = parse_json(text, self.state.settings.max_json_depth, "message")
        engine = self.state.sequences
        if isinstance(document, dict) and "control" in document:
            control = document["control"]
            if control == "end":
                model, steps = await engine.end(self.name, self.sequence_id, self.caller)
                reply = SequenceEnded(
                    model=self.name, version=model.version, sequence_id=self.sequence_id, step=steps
                )
                return "end", reply.model_dump(mode="json")
            if control == "resume":
                return "resume", await self._resume(document.get("state"))
            raise InvalidInput(
                f"unknown control {control!r}"[:200], field="control", allowed=["resume", "end"]
            )
        try:
            keyframe = Keyframe.model_validate(document)
        except ValidationError as error:  # the client's message: refused, not a bug
            raise invalid_input_of(error) from None
        self.state.limits.keyframes([keyframe])
        answer = await engine.step(
            self.name,
            self.sequence_id,
            [keyframe],
            start=not self.started,
            version=self.version,
            alias=self.alias,
            caller=self.caller,
        )
        self.started, self.model = True, answer.model
        return "keyframe", step_response(answer).model_dump(mode="json")

    async def _resume(self, token: object) -> dict[str, Any]:
        """Carry on from ``token`` under the sequence id it is bound to."""
        if not isinstance(token, str):
            raise InvalidInput("resume needs a state token string", field="state")
        engine = self.state.sequences
        sequence_id = engine.token_sequence(self.name, token, self.caller)
        answer = await engine.resume(self.name, sequence_id, token, self.caller)
        if self.started and sequence_id != self.sequence_id:
            with contextlib.suppress(ServiceError):  # the connection's own, now left
                await engine.end(self.name, self.sequence_id, self.caller)
        self.sequence_id, self.started, self.model = sequence_id, True, answer.model
        return {
            "model": answer.model.name,
            "version": answer.model.version,
            "sequence_id": self.sequence_id,
            "step": answer.step,
            "state": answer.token,
            "resumed": True,
        }


def _text_of(message: MutableMapping[str, Any]) -> str:
    # A binary frame is read as UTF-8 JSON too (bad bytes: a JSON error reply).
    return message.get("text") or (message.get("bytes") or b"").decode("utf-8", "replace")


async def _refuse(ws: WebSocket, reason: str) -> None:
    """Accept, then close with 1008 and the reason (a refused handshake tells no reason)."""
    await ws.accept()
    await ws.close(code=WS_POLICY_VIOLATION, reason=reason.encode()[:120].decode(errors="ignore"))


@router.websocket("/{name}/stream")
async def stream(
    ws: WebSocket, name: str, version: int | None = None, alias: str | None = None
) -> None:
    """One sequence per connection (see the module docstring)."""
    service: Service = ws.app.state.gnet
    if not origin_allowed(ws.headers.get("origin"), ws.headers.get("host"), service.settings):
        await _refuse(ws, "origin not allowed: see GNET_WS_ALLOWED_ORIGINS")
        return
    peer = ws.client.host if ws.client else None
    with contextlib.ExitStack() as held:
        try:
            caller = service.callers.identify(ws.headers.getlist(KEY_HEADER), peer)
            held.enter_context(service.callers.websocket(caller))  # one of its places
        except ServiceError as error:
            await _refuse(ws, error.message)
            return
        await ws.accept()
        await _serve(ws, _Stream(ws, name, version, alias, caller))


async def _serve(ws: WebSocket, stream: _Stream) -> None:
    service = stream.state
    metrics = service.metrics
    try:
        while True:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                break
            started = time.perf_counter()
            method, outcome = "message", "ok"
            try:
                text = _text_of(message)
                wait = service.callers.bytes_wait(stream.caller, len(text))
                if wait > 0:  # over its byte rate: this message waits, the next is unread
                    await asyncio.sleep(wait)
                async with service.admission.admit(stream.caller, cost_of_bytes(len(text))):
                    method, reply = await stream.answer(text)
            except (ServiceError, ApiError, FeaturizationError) as error:
                api = api_error_of(error)
                assert api is not None
                reply, outcome = error_body(api), api.code
            except Exception as error:  # a bug: said, logged, and the connection kept
                log.error("unhandled error on a WebSocket message", exc_info=error)
                reply = error_body(ApiError(500, "internal_error", INTERNAL))
                outcome = "internal_error"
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
                await service.sequences.end(stream.name, stream.sequence_id, stream.caller)
