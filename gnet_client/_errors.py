"""What the client raises::

GNetError          base class
├── ServiceError   the service answered an error: status, code, field, message, detail
└── StreamClosed   the stream was ended or could not be resumed
"""

from __future__ import annotations

from typing import Any


class GNetError(Exception):
    """Base class of the client's errors."""


class ServiceError(GNetError):
    """An error answer, in the service's one error shape (``{"error", "detail"}``)."""

    def __init__(self, body: dict[str, Any], status: int | None = None) -> None:
        detail = body.get("detail") if isinstance(body.get("detail"), dict) else {}
        self.detail: dict[str, Any] = dict(detail or {})
        self.status = status if status is not None else self.detail.get("status")
        self.code: str = str(self.detail.get("code", "error"))
        self.field: str | None = self.detail.get("field")
        self.message = str(body.get("error", "error"))
        where = f" ({self.field})" if self.field else ""
        super().__init__(f"{self.code}{where}: {self.message}")


class StreamClosed(GNetError):
    """The stream ended, or could not be resumed."""
