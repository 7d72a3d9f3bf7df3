"""Field paths as every error names them: ``keyframes[0].nodes[1].label``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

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


def message_of(problem: Mapping[str, Any]) -> str:
    """A validation problem in the words every error uses: a field a node or an edge does
    not have (slotted dataclasses, which pydantic words as a keyword argument) is worded
    as the models word one."""
    if problem.get("type") == "unexpected_keyword_argument":
        return "Extra inputs are not permitted"
    return str(problem.get("msg", "invalid")).removeprefix("Value error, ")


def invalid_input_of(error: ValidationError) -> InvalidInput:
    """A client's document refused by its schema, as the one domain error (422 over HTTP),
    naming the first problem and where it is."""
    first = error.errors(include_url=False)[0]
    return InvalidInput(
        message_of(first), field=field_from_loc(first["loc"]), code="invalid_request"
    )
