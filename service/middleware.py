"""Pure ASGI middleware: request id, access log and metrics; the body limit; admission.

Pure ASGI (not ``BaseHTTPMiddleware``) so that nothing buffers or re-wraps
the body and a streamed request can be cut off as soon as it passes the
limit. Routes tell the middleware which model and version answered through
:class:`RequestInfo`, held in a context variable for the request's life.
"""

from __future__ import annotations

import contextlib
import logging
import re
import time
from contextvars import ContextVar
from dataclasses import dataclass

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.dataplane.admission import Admission
from service.dataplane.callers import KEY_HEADER, Callers
from service.errors import ApiError, BodyTooLarge, as_api_error, error_response
from service.failures import Overloaded, QuotaExceeded, ServiceError
from service.logs import request_id_from, reset_request_id, set_request_id
from service.metrics import Metrics

access_log = logging.getLogger("gnet.access")


@dataclass
class RequestInfo:
    """Filled in by the route once it knows; read back for logs and metrics."""

    model: str = ""
    version: str = ""


_info: ContextVar[RequestInfo | None] = ContextVar("gnet_request_info", default=None)


def note_model(name: str, version: int) -> None:
    """Record which model version is answering the current request."""
    info = _info.get()
    if info is not None:
        info.model, info.version = name, str(version)


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", []):
        if key.lower() == name:
            return str(value.decode("latin-1"))
    return None


class RequestContextMiddleware:
    """Request id in and out, one JSON access-log line, request count and latency."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "websocket":
            await self._websocket(scope, receive, send)
            return
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        request_id = request_id_from(_header(scope, b"x-request-id"))
        token = set_request_id(request_id)
        info = RequestInfo()
        info_token = _info.set(info)
        started = time.perf_counter()
        status = 500
        started_response = False

        async def send_with_id(message: Message) -> None:
            nonlocal status, started_response
            if message["type"] == "http.response.start":
                status, started_response = int(message["status"]), True
                headers = [h for h in message.get("headers", []) if h[0].lower() != b"x-request-id"]
                headers.append((b"x-request-id", request_id.encode()))
                message = {**message, "headers": headers}
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        except Exception as error:
            # Answer here rather than in Starlette's outermost handler, so that even
            # a 500 carries the request id; re-raise only if a response had started.
            if started_response:
                raise
            access_log.error("unhandled error", exc_info=error)
            await error_response(
                ApiError(500, "internal_error", "internal error; see the server log")
            )(scope, receive, send_with_id)
        finally:
            seconds = time.perf_counter() - started
            route = getattr(scope.get("route"), "path", None) or "unmatched"
            self.metrics.requests.labels(route, info.model, info.version, str(status)).inc()
            self.metrics.latency.labels(route, info.model, info.version).observe(seconds)
            access_log.info(
                "%s %s %s",
                scope.get("method"),
                scope.get("path"),
                status,
                extra={
                    "fields": {
                        "method": scope.get("method"),
                        "path": scope.get("path"),
                        "route": route,
                        "status": status,
                        "duration_ms": round(1000 * seconds, 3),
                        "model": info.model or None,
                        "version": info.version or None,
                    }
                },
            )
            _info.reset(info_token)
            reset_request_id(token)

    async def _websocket(self, scope: Scope, receive: Receive, send: Send) -> None:
        """A WebSocket connection: its id (in the accept's headers and every log line of
        the connection), and one access line when it closes; the stream route counts
        and times each message (``gnet_stream_messages_total``)."""
        request_id = request_id_from(_header(scope, b"x-request-id"))
        token = set_request_id(request_id)
        info = RequestInfo()
        info_token = _info.set(info)
        started = time.perf_counter()
        close_code: int | None = None

        async def send_with_id(message: Message) -> None:
            nonlocal close_code
            if message["type"] == "websocket.accept":
                headers = list(message.get("headers") or [])
                headers.append((b"x-request-id", request_id.encode()))
                message = {**message, "headers": headers}
            elif message["type"] == "websocket.close":
                close_code = int(message.get("code", 1000))
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            seconds = time.perf_counter() - started
            route = getattr(scope.get("route"), "path", None) or "unmatched"
            access_log.info(
                "WEBSOCKET %s closed",
                scope.get("path"),
                extra={
                    "fields": {
                        "method": "WEBSOCKET",
                        "path": scope.get("path"),
                        "route": route,
                        "close_code": close_code,
                        "duration_ms": round(1000 * seconds, 3),
                        "model": info.model or None,
                        "version": info.version or None,
                    }
                },
            )
            _info.reset(info_token)
            reset_request_id(token)


class BodyLimitMiddleware:
    """413 for a body over ``limit`` bytes: by Content-Length up front, else while it streams."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = _header(scope, b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            await self._refuse(scope, receive, send)
            return
        received = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.limit:
                    raise BodyTooLarge(self.limit)
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge:
            if started:
                raise
            await self._refuse(scope, receive, send)

    async def _refuse(self, scope: Scope, receive: Receive, send: Send) -> None:
        response = error_response(
            ApiError(
                413,
                "body_too_large",
                f"request body exceeds the limit GNET_MAX_BODY_BYTES = {self.limit} bytes",
                field="body",
            )
        )
        await response(scope, receive, send)


# The POST routes that run a model: refused from their headers when they cannot be
# admitted, and admitted against GNET_MAX_INFLIGHT only once their body is complete.
MODEL_WORK = re.compile(
    r"^/(v1/models/[^/]+/(predict(/batch)?|embed|echo|sequences/[^/]+)"
    r"|v2/models/[^/]+(/versions/[^/]+)?/infer)$"
)


KEY_HEADER_BYTES = KEY_HEADER.encode()


class AdmissionMiddleware:
    """Model work in this order: the caller identified from its headers (401 before
    anything else, so an unauthenticated request resolves no model), refused from its
    headers when its caller or the server is at its in-flight limit or its declared
    length is over its byte rate; then its body read whole (a chunked body charged to
    the byte rate as it arrives), and only then an in-flight place taken
    (:mod:`service.dataplane.admission`). A slow body so holds a connection (which
    ``service/connection_guard.py`` times out), never a place. 431 for headers past
    ``GNET_MAX_HEADER_BYTES`` (HTTP and WebSocket alike)."""

    def __init__(self, app: ASGIApp, max_header_bytes: int) -> None:
        self.app = app
        self.max_header_bytes = max_header_bytes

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
        service = scope["app"].state.gnet  # Starlette puts the app in the scope
        client = scope.get("client")
        admission: Admission = service.admission
        declared = _header(scope, b"content-length")
        try:
            caller = service.callers.identify(
                header_values(scope, KEY_HEADER_BYTES), client and client[0]
            )
            admission.check(caller)  # refused from the headers: its body is never read
            if declared is not None and declared.isdigit():  # charged before it is read
                service.callers.charge_bytes(caller, int(declared))
        except ServiceError as error:
            await self._refuse_unread(scope, receive, send, as_api_error(error))
            return
        chunked = declared is None or not declared.isdigit()
        body, over_quota = await _read_body(receive, service.callers, caller if chunked else None)
        if body is None:
            return  # the client went away before its body was complete
        if over_quota is not None:  # read to its end (bounded by the body limit), not parsed
            await error_response(as_api_error(over_quota))(scope, receive, send)
            return
        with contextlib.ExitStack() as held:
            try:
                held.enter_context(admission.admit(caller))
            except Overloaded as error:
                await error_response(as_api_error(error))(scope, receive, send)
                return
            await self.app(scope, _replay(body, receive), send)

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
    """The whole body (None if the client disconnected first); each chunk of a body of
    no declared length charged to ``chunked_caller``'s byte rate as it arrives — past
    the rate the rest is read and dropped, and the refusal returned beside it (a client
    still sending would otherwise see its connection reset, not the 429)."""
    chunks: list[bytes] = []
    refusal: QuotaExceeded | None = None
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":
            return None, None
        chunk = message.get("body", b"")
        if chunk and refusal is None:
            try:
                if chunked_caller is not None:
                    callers.charge_bytes(chunked_caller, len(chunk))
                chunks.append(chunk)
            except QuotaExceeded as error:
                refusal, chunks = error, []
        if not message.get("more_body", False):
            return b"".join(chunks), refusal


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
