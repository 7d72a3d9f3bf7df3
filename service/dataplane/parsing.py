"""JSON of a body or a message, parsed with a nesting limit.

``json.loads`` recurses once per level: 200,000 nested ``[`` raised
``RecursionError`` (a 500, and a WebSocket dropped without a close frame).
Its C scanner raises that cleanly (it counts its own recursion), so it is
caught here and refused as too deep; a value that did parse is measured
level by level (no recursion) and held to ``GNET_MAX_JSON_DEPTH`` — no
contract document nests deeper than a v2 tensor's rank plus three. The plain
``json.loads`` stays the parser, so what it accepts and how it words a
refusal are unchanged (``tests/test_v2_parsing.py``).
"""

from __future__ import annotations

import json
from typing import Any

from service.failures import InvalidInput, LimitExceeded


def depth_of(value: Any, limit: int) -> int:
    """The nesting depth of a parsed JSON value, counting stops once past ``limit``."""
    level, frontier = 0, [value]
    while frontier:
        containers = [v for v in frontier if isinstance(v, list | dict)]
        if not containers:
            return level
        level += 1
        if level > limit:
            return level
        frontier = [
            child
            for container in containers
            for child in (container.values() if isinstance(container, dict) else container)
        ]
    return level


def too_deep(limit: int, field: str) -> LimitExceeded:
    return LimitExceeded(
        f"JSON nests deeper than the limit GNET_MAX_JSON_DEPTH = {limit}", field=field
    )


def parse_json(data: str | bytes, max_depth: int, field: str) -> Any:
    """The parsed value; :class:`InvalidInput` naming ``field`` if it is not JSON or too deep."""
    try:
        value = json.loads(data)
    except RecursionError as error:
        raise too_deep(max_depth, field) from error
    except (ValueError, UnicodeDecodeError) as error:
        raise InvalidInput(f"{field} is not valid JSON: {error}", field=field) from error
    if depth_of(value, max_depth) > max_depth:
        raise too_deep(max_depth, field)
    return value
