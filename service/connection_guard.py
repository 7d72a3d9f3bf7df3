"""Connections bounded in time and bytes before the app sees them: uvicorn's httptools
protocol with the deadlines and caps of haproxy's ``timeout http-request``.

uvicorn alone times out nothing before a request's headers are complete, and
httptools has no header cap: 520 connections that send nothing, or 8 that
send 16 MB of headers that never end, held the server (issue 27). Per
connection this protocol adds:

* a **header deadline** (``GNET_HEADER_TIMEOUT_S``): the request line and headers
  must be complete this long after the connection opened (or, on a kept-alive
  connection, after the next request's first byte), else the connection is
  closed (408 when something had arrived);
* a **header byte cap** that holds whichever parser runs
  (``GNET_MAX_HEADER_BYTES``): bytes fed while the headers are unfinished are
  counted, past the cap the answer is 431 and the connection is closed;
* a **body deadline** as a minimum rate: after ``GNET_BODY_TIMEOUT_S`` of grace
  the body must have come at ``GNET_BODY_MIN_BYTES_PER_S`` on average since its
  headers (time the server itself paused reading is not counted), else 408;
* a **connection cap that never starves health**: past ``GNET_MAX_CONNECTIONS``
  open connections a request is answered 503, except the health and readiness
  probes (:data:`PROBES`), which are answered on every connection.

Kept-alive idle connections close after ``GNET_KEEP_ALIVE_S`` (uvicorn's own
timer). Nothing here reads a model, a caller or a route: that comes after.
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass
from typing import Any

import httptools
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from service.logs import request_id_from
from service.whole_answers import hold_heads

PROBES = frozenset({"/healthz", "/readyz", "/v2/health/live", "/v2/health/ready"})
BODY_CHECK_S = 0.5  # how often a body's rate is looked at


@dataclass(frozen=True)
class ConnectionLimits:
    header_timeout_s: float
    max_header_bytes: int
    body_timeout_s: float
    body_min_bytes_per_s: float
    max_connections: int


def _error_body(status: int, code: str, message: str, request_id: str) -> bytes:
    """The one error shape (``service/errors.py``), written without the app."""
    detail = {
        "status": status,
        "code": code,
        "message": message,
        "field": "headers" if status == 431 else None,
        "allowed": None,
        "request_id": request_id,
    }
    return json.dumps({"error": message, "detail": detail}).encode()


def _raw_answer(status: int, reason: str, code: str, message: str) -> bytes:
    """A complete HTTP/1.1 answer in the one error shape, closing the connection."""
    request_id = request_id_from(None)
    body = _error_body(status, code, message, request_id)
    head = (
        f"HTTP/1.1 {status} {reason}\r\ncontent-type: application/json\r\n"
        f"content-length: {len(body)}\r\nx-request-id: {request_id}\r\n"
        "connection: close\r\n\r\n"
    )
    return head.encode("ascii") + body


def guarded_protocol(limits: ConnectionLimits) -> type[asyncio.Protocol]:
    """uvicorn's ``http`` protocol class, held to ``limits``."""

    refused = (
        f"too many open connections: the limit GNET_MAX_CONNECTIONS = "
        f"{limits.max_connections} is reached; retry shortly (health and readiness are "
        "answered on every connection)"
    )

    async def too_many_connections(scope: Any, receive: Any, send: Any) -> None:
        request_id = request_id_from(None)
        body = _error_body(503, "too_many_connections", refused, request_id)
        headers = [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body)).encode()),
            (b"x-request-id", request_id.encode()),
            (b"retry-after", b"1"),
            (b"connection", b"close"),
        ]
        await send({"type": "http.response.start", "status": 503, "headers": headers})
        await send({"type": "http.response.body", "body": body, "more_body": False})

    class GuardedHttpToolsProtocol(HttpToolsProtocol):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.limit_concurrency = None  # ours below, which answers the probes
            self._awaiting_headers = True
            self._header_bytes = 0
            self._header_timer: asyncio.TimerHandle | None = None
            self._body_timer: asyncio.TimerHandle | None = None
            self._body_started = 0.0
            self._body_bytes = 0
            self._paused_s = 0.0

        # -- the header deadline and byte cap ------------------------------------------

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._arm_header_timer()

        def _arm_header_timer(self) -> None:
            if self._header_timer is None:
                self._header_timer = self.loop.call_later(
                    limits.header_timeout_s, self._headers_too_slow
                )

        def _cancel_timers(self) -> None:
            for timer in (self._header_timer, self._body_timer):
                if timer is not None:
                    timer.cancel()
            self._header_timer = self._body_timer = None

        def _close_with(self, answer: bytes | None) -> None:
            self._cancel_timers()
            if self.transport.is_closing():
                return
            if answer is not None and not (self.cycle and self.cycle.response_started):
                self.transport.write(answer)
            self.transport.close()

        def _headers_too_slow(self) -> None:
            self._header_timer = None
            if not self._awaiting_headers:
                return
            nothing_yet = self._header_bytes == 0
            self._close_with(
                None
                if nothing_yet
                else _raw_answer(
                    408,
                    "Request Timeout",
                    "header_timeout",
                    "request headers not complete within GNET_HEADER_TIMEOUT_S = "
                    f"{limits.header_timeout_s:g} s",
                )
            )

        def data_received(self, data: bytes) -> None:
            if self._awaiting_headers:
                self._arm_header_timer()  # a kept-alive connection's next request began
                self._header_bytes += len(data)
            super().data_received(data)
            if self._awaiting_headers and self._header_bytes > limits.max_header_bytes:
                self._close_with(
                    _raw_answer(
                        431,
                        "Request Header Fields Too Large",
                        "headers_too_large",
                        f"request headers exceed the limit GNET_MAX_HEADER_BYTES = "
                        f"{limits.max_header_bytes} bytes",
                    )
                )

        def on_headers_complete(self) -> None:
            self._awaiting_headers = False
            if self._header_timer is not None:
                self._header_timer.cancel()
                self._header_timer = None
            if self.parser.should_upgrade() and self._should_upgrade():
                super().on_headers_complete()  # a WebSocket: its own protocol takes over
                return
            path = httptools.parse_url(self.url).path.decode("ascii", "replace")
            app = self.app
            if len(self.connections) > limits.max_connections and path not in PROBES:
                self.app = too_many_connections  # this request only
            try:
                super().on_headers_complete()
            finally:
                self.app = app
            hold_heads(self.cycle)
            self._body_started, self._body_bytes, self._paused_s = time.monotonic(), 0, 0.0
            self._body_timer = self.loop.call_later(BODY_CHECK_S, self._check_body_rate)

        # -- the body's minimum rate -----------------------------------------------------

        def on_body(self, body: bytes) -> None:
            self._body_bytes += len(body)
            super().on_body(body)

        def on_message_complete(self) -> None:
            if self._body_timer is not None:
                self._body_timer.cancel()
                self._body_timer = None
            super().on_message_complete()
            # What comes next on this connection is the next request's head.
            self._awaiting_headers, self._header_bytes = True, 0

        def _check_body_rate(self) -> None:
            self._body_timer = None
            if self.transport.is_closing() or self.cycle is None or not self.cycle.more_body:
                return
            if self.flow.read_paused:  # the app has not read what came: not the client's fault
                self._paused_s += BODY_CHECK_S
            elapsed = time.monotonic() - self._body_started - self._paused_s
            owed = limits.body_min_bytes_per_s * (elapsed - limits.body_timeout_s)
            if self._body_bytes < owed:
                self._close_with(
                    _raw_answer(
                        408,
                        "Request Timeout",
                        "body_timeout",
                        f"request body too slow: {self._body_bytes} bytes in {elapsed:.0f} s, "
                        f"under GNET_BODY_MIN_BYTES_PER_S = {limits.body_min_bytes_per_s:g} "
                        f"after GNET_BODY_TIMEOUT_S = {limits.body_timeout_s:g} s",
                    )
                )
                return
            self._body_timer = self.loop.call_later(BODY_CHECK_S, self._check_body_rate)

        def handle_websocket_upgrade(self) -> None:
            self._cancel_timers()
            super().handle_websocket_upgrade()

        def connection_lost(self, exc: Exception | None) -> None:
            self._cancel_timers()
            super().connection_lost(exc)

    return GuardedHttpToolsProtocol
