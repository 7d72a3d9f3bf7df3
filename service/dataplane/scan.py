"""Count before parsing: how many JSON objects a ``/v1`` body holds, from its bytes.

A body's parse costs what it holds, not what it weighs: 1 MiB of empty
keyframes (``{"keyframes":[{},{},…]}``, ~350,000 objects) took 1.5 s and
228 MB to parse before the keyframe limit refused it. Every object of a valid
``/v1`` body is the body itself, an instance, a source, or a keyframe, node or
edge, and each of the last three costs at least one unit of the work budget
(``GNET_MAX_REQUEST_WORK``), so a body with more objects than
:func:`object_bound` can never be served: it is refused from this count,
before the parse. The count is ``bytes.count`` (C speed, no copy); only a body
over the bound is counted again without its strings (a ``{`` inside a label
is not an object), so a valid body is never refused by it.
"""

from __future__ import annotations

import re

from service.failures import LimitExceeded

_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


def object_bound(max_request_work: int, max_batch: int) -> int:
    """The most JSON objects a servable body holds: root, instances and their sources,
    and one per keyframe, node and edge (each one work unit at least)."""
    return max_request_work + 2 * max_batch + 2


def objects_in(raw: bytes, bound: int) -> int:
    """The JSON objects of ``raw``, exactly once it is over ``bound`` (an upper bound below)."""
    upper = raw.count(b"{")
    if upper <= bound:
        return upper
    return _STRING.sub(b"", raw).count(b"{")


def check_objects(raw: bytes, bound: int, setting_limit: int) -> None:
    """:class:`LimitExceeded` naming the work budget when ``raw`` holds too many objects."""
    found = objects_in(raw, bound)
    if found > bound:
        raise LimitExceeded(
            f"the body holds {found} JSON objects (keyframes, nodes, edges), more than the "
            f"limit GNET_MAX_REQUEST_WORK = {setting_limit} work units allows; refused "
            "before it was parsed",
            field="body",
        )
