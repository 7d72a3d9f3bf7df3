"""HTTP's one entry into the data plane: the caller from its headers, the body read whole,
then an in-flight place and a fair turn (issue 27: a slow body must cost its own
caller's quota only), then the model work answered (:mod:`service.http_direct`).

Pure ASGI, between the body limit (``service/middleware.py``) and FastAPI, which
answers everything else (health, metadata, the store, sequences, the page) and
any model-work request whose path or query the direct routes do not recognise.
"""

from __future__ import annotations

import asyncio
import functools
import re

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.assembly import Service
from service.dataplane.admission import cost_of_bytes
from service.dataplane.callers import KEY_HEADER, Callers
from service.dataplane.recording import note_client_gone
from service.errors import ApiError, as_api_error, error_response
from service.failures import ClientGone, Overloaded, QuotaExceeded, ServiceError
from service.http_direct import answer, direct_route, inflated
from service.middleware import header

# The POST routes that run a model: refused from their headers when they cannot be
# admitted, and admitted against GNET_MAX_INFLIGHT only once their body is complete.
MODEL_WORK = re.compile(
    r"^/(v1/models/[^/]+/(predict(/batch)?|embed|echo|sequences/[^/]+)"
    r"|v2/models/[^/]+(/versions/[^/]+)?/infer)$"
)


KEY_HEADER_BYTES = KEY_HEADER.encode()


class HttpEntry:
    """Model work in this order: the caller identified from its headers (401 before
    anything else, so an unauthenticated request resolves no model) and one of its
    places taken, refused from its headers when the caller or the server is at its
    in-flight limit; a caller over its byte rate waits on itself in that place (its
    declared length charged, its body unread meanwhile), refused only past
    ``GNET_CALLER_MAX_WAIT_S``; then its body read whole (a chunked body charged to the
    byte rate as it arrives, and read at that rate) and inflated if compressed (charged
    on its inflated size), and only then one of the server's places taken, its turn given fairly by
    cost among the callers waiting (:mod:`service.dataplane.admission`), the request
    leaving the queue if its client goes. A slow body so holds a connection (which
    ``service/connection_guard.py`` times out) and its own caller's place, never one of
    the server's. A client gone before its answer is logged as 499. 431 for headers
    past ``GNET_MAX_HEADER_BYTES`` (HTTP and WebSocket alike)."""

    def __init__(self, app: ASGIApp, max_header_bytes: int, echo: bool = False) -> None:
        self.app = app
        self.max_header_bytes = max_header_bytes
        self.echo = echo  # the bench echo route is mounted (GNET_BENCH_ECHO)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        size = sum(len(k) + len(v) for k, v in scope.get("headers", []))
        if size > self.max_header_bytes:
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 1008})
                return
            refused = ApiError(
                431,
                "headers_too_large",
                f"request headers of {size} bytes exceed the limit "
                f"GNET_MAX_HEADER_BYTES = {self.max_header_bytes}",
                field="headers",
            )
            await self._refuse_unread(scope, receive, send, refused)
            return
        if scope["type"] != "http" or scope.get("method") != "POST":
            await self.app(scope, receive, send)
            return
        if not MODEL_WORK.match(scope.get("path", "")):
            await self.app(scope, receive, send)
            return
        service: Service = scope["app"].state.gnet  # Starlette puts the app in the scope
        declared = header(scope, b"content-length")
        try:
            caller, wait = self._placed(service, scope, declared)
        except ServiceError as error:
            await self._refuse_unread(scope, receive, send, as_api_error(error))
            return
        try:
            chunked = declared is None or not declared.isdigit()
            await self._model_work(service, caller, wait, chunked, scope, receive, send)
        finally:
            service.admission.release_place(caller)

    @staticmethod
    def _placed(service: Service, scope: Scope, declared: str | None) -> tuple[str, float]:
        """The caller, one of its places taken (refused from the headers), and how long
        it waits on its byte rate (its declared length charged before its body is read)."""
        client = scope.get("client")
        caller = service.callers.identify(
            header_values(scope, KEY_HEADER_BYTES), client and client[0]
        )
        service.admission.take_place(caller)
        try:  # no declared length: the body is charged as it comes (_read_body)
            wait = 0.0
            if declared is not None and declared.isdigit():
                wait = service.callers.bytes_wait(caller, int(declared))
        except BaseException:
            service.admission.release_place(caller)
            raise
        return caller, wait

    async def _model_work(
        self,
        service: Service,
        caller: str,
        wait: float,
        chunked: bool,
        scope: Scope,
        receive: Receive,
        send: Send,
    ) -> None:
        if wait > 0:  # over its byte rate: it waits on itself, in its own place, body unread
            await asyncio.sleep(wait)
        body, over_quota = await _read_body(receive, service.callers, caller if chunked else None)
        if body is None:
            note_client_gone()  # went away before its body was complete
            return
        try:
            if over_quota is not None:  # read to its end (bounded by the body limit), not parsed
                raise over_quota
            body = await _decoded(service, caller, scope, body)
        except (ServiceError, ApiError) as error:
            refused = error if isinstance(error, ApiError) else as_api_error(error)
            await error_response(refused)(scope, receive, send)
            return
        gone = functools.partial(_disconnected, receive)  # only listened to while queued
        try:  # a place of the server's now, and the turn its cost earns among those waiting
            async with service.admission.turn(caller, cost_of_bytes(len(body)), gone):
                direct = direct_route(scope, self.echo)
                if direct is not None:
                    await answer(service, direct, body, caller, scope, receive, send)
                else:
                    await self.app(scope, _replay(body, receive), send)
        except Overloaded as error:
            await error_response(as_api_error(error))(scope, receive, send)
        except ClientGone:
            note_client_gone()  # left while queued: it never ran

    @staticmethod
    async def _refuse_unread(scope: Scope, receive: Receive, send: Send, error: ApiError) -> None:
        """Refused before its body was read: the connection is closed after the answer, so
        that the server does not read (and parse the framing of) a body it will not use —
        a client sending 1 MiB bodies as fast as it can would otherwise cost the event loop
        their bytes even when every one is refused."""
        error.headers["Connection"] = "close"
        await error_response(error)(scope, receive, send)


def header_values(scope: Scope, name: bytes) -> list[str]:
    """Every value of one header, in the order sent."""
    return [
        value.decode("latin-1") for key, value in scope.get("headers", []) if key.lower() == name
    ]


async def _read_body(
    receive: Receive, callers: Callers, chunked_caller: str | None
) -> tuple[bytes | None, QuotaExceeded | None]:
    """The whole body (None if the client disconnected first); a body of no declared
    length charged to ``chunked_caller``'s byte rate chunk by chunk as it arrives and read
    at that rate (the next chunk waits, as a declared length waits before its body), and
    past ``GNET_CALLER_MAX_WAIT_S`` of waiting in all the rest read and dropped, the
    refusal returned beside it (a client still sending would otherwise see its
    connection reset, not the 429)."""
    chunks: list[bytes] = []
    refusal: QuotaExceeded | None = None
    waited = 0.0
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":
            return None, None
        chunk = message.get("body", b"")
        if chunk and refusal is None:
            try:
                if chunked_caller is not None:
                    wait = callers.bytes_wait(chunked_caller, len(chunk), waited)
                    if wait > 0:
                        await asyncio.sleep(wait)
                        waited += wait
                chunks.append(chunk)
            except QuotaExceeded as error:
                refusal, chunks = error, []
        if not message.get("more_body", False):
            return b"".join(chunks), refusal


async def _decoded(service: Service, caller: str, scope: Scope, raw: bytes) -> bytes:
    """The body inflated when it came compressed, its inflated bytes what it costs: the
    extra over what was sent is charged to the caller's byte rate (a wait, as for a
    declared length), and the request goes on as if sent plain."""
    encoding = header(scope, b"content-encoding")
    if encoding is None or encoding.strip().lower() in ("", "identity"):
        return raw
    body = inflated(raw, encoding, service.settings.max_body_bytes)
    wait = service.callers.bytes_wait(caller, len(body) - len(raw))
    if wait > 0:
        await asyncio.sleep(wait)
    scope["headers"] = [
        (k, v)
        for k, v in scope["headers"]
        if k.lower() not in (b"content-encoding", b"content-length")
    ] + [(b"content-length", str(len(body)).encode())]
    return body


async def _disconnected(receive: Receive) -> None:
    """Returns once the client has gone (the body is whole: nothing else can come)."""
    while (await receive())["type"] != "http.disconnect":
        pass


def _replay(body: bytes, receive: Receive) -> Receive:
    """A ``receive`` that hands the app the body already read, then waits as before."""
    sent = False

    async def replay() -> Message:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replay
