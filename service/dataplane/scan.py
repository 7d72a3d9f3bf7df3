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

The objects alone do not see a family's own cost per keyframe (a chain step costs
:data:`~service.dataplane.limits.CHAIN_KEYFRAME_WORK` units with one node or none),
so a large body is also read by the C JSON scanner (:func:`shallow_read`) and held
to the cost limits before pydantic makes an object of it: 64 × 256 one-node chain
keyframes (740 KB) are refused in milliseconds, not after a 0.2 s parse that holds
the interpreter and 18 MB. A model that holds a bounded number of tracks at once (a
chain model's slots) refuses a keyframe of more nodes from the same read: 16 keyframes
of 33 nodes and 1,024 edges (1 MB) took an 85 ms parse to be refused by the
featurization.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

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


def check_objects(raw: bytes, bound: int, setting_limit: int) -> int:
    """:class:`LimitExceeded` naming the work budget when ``raw`` holds too many objects;
    else an upper bound of the objects it holds."""
    found = objects_in(raw, bound)
    if found > bound:
        raise LimitExceeded(
            f"the body holds {found} JSON objects (keyframes, nodes, edges), more than the "
            f"limit GNET_MAX_REQUEST_WORK = {setting_limit} work units allows; refused "
            "before it was parsed",
            field="body",
        )
    return found


@dataclass(frozen=True)
class Shallow:
    """What the C JSON scanner read of a ``/v1`` body, per sequence (the body itself, or
    each of its ``instances``)."""

    counts: list[tuple[int, int, int]]  # (keyframes, nodes, edges)
    widest: list[tuple[int, int]]  # (the keyframe with the most nodes, its nodes)


def shallow_read(raw: bytes) -> Shallow | None:
    """(keyframes, nodes, edges) of each sequence of a ``/v1`` body (the body itself, or
    each of its ``instances``), and each one's widest keyframe (the first with the most
    nodes), read by the C JSON scanner alone (no pydantic object made): what the cost
    limits, and a model that holds a bounded number of tracks a keyframe, can refuse
    before a large body's full parse. None for a body not of the expected shape, which
    the full parse then refuses with its own words."""
    try:
        document = json.loads(raw)
    except (ValueError, RecursionError):
        return None
    if not isinstance(document, dict):
        return None
    instances = document.get("instances", [document])
    if not isinstance(instances, list):
        return None
    counts: list[tuple[int, int, int]] = []
    widest: list[tuple[int, int]] = []
    for instance in instances:
        frames = instance.get("keyframes") if isinstance(instance, dict) else None
        if not isinstance(frames, list):
            return None
        nodes = edges = 0
        wide = (0, -1)
        for index, frame in enumerate(frames):
            if not isinstance(frame, dict):
                return None
            found_nodes, found_edges = frame.get("nodes", ()), frame.get("edges", ())
            here = len(found_nodes) if isinstance(found_nodes, list) else 0
            nodes += here
            edges += len(found_edges) if isinstance(found_edges, list) else 0
            if here > wide[1]:
                wide = (index, here)
        counts.append((len(frames), nodes, edges))
        widest.append(wide)
    return Shallow(counts, widest)
