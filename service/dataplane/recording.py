"""Which model version answered the current request: noted where the model is resolved,
read back by each transport's access line and metrics.

A context variable for the request's life, set by the transport's request context
(``service/middleware.py`` over HTTP) and filled by the data plane once it knows.
"""

from __future__ import annotations

from contextvars import ContextVar, Token
from dataclasses import dataclass


@dataclass
class RequestInfo:
    """Filled in once the model is known; read back for logs and metrics."""

    model: str = ""
    version: str = ""
    client_gone: bool = False  # it left before its answer: logged as 499, not 500


_info: ContextVar[RequestInfo | None] = ContextVar("gnet_request_info", default=None)


def begin_request() -> tuple[RequestInfo, Token[RequestInfo | None]]:
    """A fresh record for the request now starting, and the token that ends it."""
    info = RequestInfo()
    return info, _info.set(info)


def end_request(token: Token[RequestInfo | None]) -> None:
    _info.reset(token)


def note_model(name: str, version: int) -> None:
    """Record which model version is answering the current request."""
    info = _info.get()
    if info is not None:
        info.model, info.version = name, str(version)


def note_client_gone() -> None:
    """The current request's client left before it could be answered."""
    info = _info.get()
    if info is not None:
        info.client_gone = True
