"""Field paths as every error names them: ``keyframes[0].nodes[1].label``."""

from __future__ import annotations

from collections.abc import Sequence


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
