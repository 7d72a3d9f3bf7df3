"""Field paths as every error names them: ``keyframes[0].nodes[1].label``."""

from __future__ import annotations

from collections.abc import Sequence

from pydantic import ValidationError

from service.failures import InvalidInput


def field_from_loc(loc: Sequence[int | str]) -> str:
    """``("body", "keyframes", 0, "nodes", 1, "label")`` → ``keyframes[0].nodes[1].label``."""
    parts = list(loc)
    if parts and parts[0] in ("body", "query", "path", "header", "cookie") and len(parts) > 1:
        parts = parts[1:]
    text = ""
    for part in parts:
        if isinstance(part, int):
            text += f"[{part}]"
        else:
            text += f".{part}" if text else str(part)
    return text or "body"


def invalid_input_of(error: ValidationError) -> InvalidInput:
    """A client's document refused by its schema, as the one domain error (422 over HTTP),
    naming the first problem and where it is."""
    first = error.errors(include_url=False)[0]
    message = str(first.get("msg", "invalid")).removeprefix("Value error, ")
    return InvalidInput(message, field=field_from_loc(first["loc"]), code="invalid_request")
