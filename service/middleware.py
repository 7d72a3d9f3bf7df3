"""Pure ASGI middleware: request id, access log and metrics; the body limit.

Pure ASGI (not ``BaseHTTPMiddleware``) so that nothing buffers or re-wraps
the body and a streamed request can be cut off as soon as it passes the
limit. The data plane tells the middleware which model and version answered
(:mod:`service.dataplane.recording`).
"""

from __future__ import annotations

import logging
import time

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.dataplane.recording import begin_request, end_request
from service.errors import ApiError, BodyTooLarge, error_response
from service.logs import request_id_from, reset_request_id, set_request_id
from service.metrics import Metrics

access_log = logging.getLogger("gnet.access")


def header(scope: Scope, name: bytes) -> str | None:
    """The first value of one request header (``name`` lower-case), if sent."""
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
        request_id = request_id_from(header(scope, b"x-request-id"))
        token = set_request_id(request_id)
        info, info_token = begin_request()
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
            if not started_response and info.client_gone:
                status = 499  # nobody to answer: nginx's word for it, not a server error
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
            end_request(info_token)
            reset_request_id(token)

    async def _websocket(self, scope: Scope, receive: Receive, send: Send) -> None:
        """A WebSocket connection: its id (in the accept's headers and every log line of
        the connection), and one access line when it closes; the stream route counts
        and times each message (``gnet_stream_messages_total``)."""
        request_id = request_id_from(header(scope, b"x-request-id"))
        token = set_request_id(request_id)
        info, info_token = begin_request()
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
            end_request(info_token)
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
        declared = header(scope, b"content-length")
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
