"""The event-chain features of a whole prefix, computed from scratch in plain Python.

A second, independent reading of :mod:`scene_graph.chain`'s docstring: no
state vector, no slots, no numpy tricks — dictionaries keyed by track ids,
the prefix walked keyframe by keyframe, every counter read off at the end.
The tests hold the incremental featurizer to it on every prefix of every demo.
"""

from __future__ import annotations

import itertools
import math
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from scene_graph import Keyframe
from scene_graph.chain import DISTANCE, MOTION, VERTICAL
from scene_graph.chain_spec import ROLES, ChainSpec


def _f32(value: float) -> float:
    return float(np.float32(value))


def _snapshot(keyframe: Keyframe, spec: ChainSpec) -> dict[str, Any]:
    nodes = {n.id: n for n in keyframe.nodes}
    positions = {
        n.id: (_f32(n.position[0]), _f32(n.position[1]))
        for n in keyframe.nodes
        if spec.positions and n.position is not None
    }
    contacts: dict[str, set[frozenset[int]]] = {r: set() for r in spec.relations}
    for e in keyframe.edges:
        if e.relation in spec.relations:
            contacts[e.relation].add(frozenset((e.source, e.target)))
    return {"ids": list(nodes), "labels": nodes, "positions": positions, "contacts": contacts}


def _same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return (
        set(a["ids"]) == set(b["ids"])
        and a["positions"] == b["positions"]
        and a["contacts"] == b["contacts"]
    )


def reference_features(keyframes: Sequence[Keyframe], spec: ChainSpec) -> dict[str, float]:
    """Feature name → value after the whole of ``keyframes``."""
    snaps = [_snapshot(k, spec) for k in keyframes]
    steps = [s for t, s in enumerate(snaps) if t == 0 or not _same(s, snaps[t - 1])]
    order: list[int] = []  # tracks in order of first sight
    label: dict[int, str] = {}
    late: dict[int, int] = {}
    born: dict[int, int] = {}
    for t_index, keyframe in enumerate(keyframes):
        for node in keyframe.nodes:
            born.setdefault(node.id, t_index)
    for s_index, snap in enumerate(steps):
        for track in snap["ids"]:
            if track not in label:
                order.append(track)
                label[track] = snap["labels"][track].label
                late[track] = int(s_index > 0)
    births: dict[int, int] = defaultdict(int)
    deaths: dict[int, int] = defaultdict(int)
    for s_index in range(1, len(steps)):
        earlier, current = set(steps[s_index - 1]["ids"]), set(steps[s_index]["ids"])
        for track in current - earlier:
            births[track] += 1
        for track in earlier - current:
            deaths[track] += 1
    scale = None
    for snap in steps:
        xy = np.array([snap["positions"][t] for t in snap["ids"] if t in snap["positions"]])
        if scale is None and len(xy) >= 2:
            spread = math.sqrt(float(np.mean(np.sum((xy - xy.mean(axis=0)) ** 2, axis=1))))
            if spread > 0:
                scale = _f32(spread)  # the state keeps it as float32
        snap["scale"] = scale

    pair: dict[frozenset[int], dict[str, Any]] = defaultdict(lambda: defaultdict(float))
    last: dict[tuple[frozenset[int], str], Any] = {}
    for s_index, snap in enumerate(steps):
        ids = snap["ids"]
        for a_pos, first_id in enumerate(ids):
            for second_id in ids[a_pos + 1 :]:
                a, b = sorted((first_id, second_id), key=order.index)
                key = frozenset((a, b))
                p = pair[key]
                first_meeting = not p["met"]
                p["met"] = 1
                touching = False
                for r in spec.relations:
                    now = key in snap["contacts"][r]
                    before = last.get((key, r), False)
                    p[f"onsets.{r}"] += now and not before
                    p[f"offsets.{r}"] += before and not now
                    p[f"in_contact.{r}"] += now
                    p[f"initial.{r}"] += first_meeting and now
                    p[f"at_start.{r}"] += s_index == 0 and now
                    last[(key, r)] = now
                    touching |= now
                if touching and not p["first_touch"]:
                    p["first_touch"] = s_index + 1
                _geometry(p, last, key, a, b, s_index, steps, spec)

    # Roles: hand and tool by class; manipulated and support by their contacts.
    role = {t: "other" for t in order}
    for t in order:
        if label[t] in spec.hand_labels:
            role[t] = "hand"
        elif label[t] in spec.tool_labels:
            role[t] = "tool"
    for name, partners in (("manipulated", ("hand", "tool")), ("support", ("manipulated",))):
        best = None
        for rank, t in enumerate(order):
            if role[t] != "other":
                continue
            keys = [frozenset((t, u)) for u in order if u != t and role[u] in partners]
            count = sum(pair[k][f"in_contact.{r}"] for k in keys for r in spec.relations)
            if count <= 0:
                continue
            earliest = min(pair[k]["first_touch"] for k in keys if pair[k]["first_touch"])
            candidate = (-count, earliest, born[t], spec.object_labels.index(label[t]), rank)
            if best is None or candidate < best[0]:
                best = (candidate, t)
        if best is not None:
            role[best[1]] = name

    out: dict[str, float] = defaultdict(float)
    alive = set(steps[-1]["ids"]) if steps else set()
    for key, p in pair.items():
        a, b = sorted(key, key=order.index)  # vertical states read "a relative to b"
        ra, rb = ROLES.index(role[a]), ROLES.index(role[b])
        names = f"{ROLES[min(ra, rb)]}-{ROLES[max(ra, rb)]}"
        for r in spec.relations:
            for counter in ("onsets", "offsets", "in_contact", "initial", "at_start"):
                out[f"{counter}.{r}.{names}"] += p[f"{counter}.{r}"]
            both = a in alive and b in alive
            out[f"contact_now.{r}.{names}"] += both and last.get((key, r), False)
        orientations = (False, True) if ra == rb else (ra > rb,)
        for flip in orientations:
            for (s_from, s_to), n in p.get("vertical_moves", {}).items():
                s_from, s_to = (2 - s_from, 2 - s_to) if flip else (s_from, s_to)
                out[f"vertical.{VERTICAL[s_from]}>{VERTICAL[s_to]}.{names}"] += n
            state = last.get((key, "vertical"))
            if state is not None:
                out[f"vertical_now.{VERTICAL[2 - state if flip else state]}.{names}"] += 1
        for kind, labels in (("distance", DISTANCE), ("motion", MOTION)):
            for (s_from, s_to), n in p.get(f"{kind}_moves", {}).items():
                out[f"{kind}.{labels[s_from]}>{labels[s_to]}.{names}"] += n
            state = last.get((key, kind))
            if state is not None:
                out[f"{kind}_now.{labels[state]}.{names}"] += 1
    for t in order:
        r = role[t]
        out[f"tracks.{r}"] += 1
        out[f"alive.{r}"] += t in alive
        out[f"births.{r}"] += births[t]
        out[f"deaths.{r}"] += deaths[t]
        out[f"late.{r}"] += late[t]
        out[f"gone.{r}"] += t not in alive
    scale = steps[-1]["scale"] if steps else None
    for name in ("tool", "manipulated", "support"):
        paths = [found for t in order if role[t] == name and (found := _path(t, steps)) is not None]
        if paths and scale:
            moved = (
                1.0,
                float(np.mean([np.float32(_f32(e[0] - s[0]) / scale) for s, e, _ in paths])),
                float(np.mean([np.float32(_f32(e[1] - s[1]) / scale) for s, e, _ in paths])),
                float(np.mean([np.float32(length / scale) for _, _, length in paths])),
            )
            for what, value in zip(("placed", "dx", "dy", "path"), moved, strict=True):
                out[f"{name}.{what}"] = value
    if spec.object_classes:
        for t in order:
            out[f"class.{role[t]}.{label[t]}"] += 1
        for key, p in pair.items():
            la, lb = sorted((label[t] for t in key), key=spec.object_labels.index)
            for r in spec.relations:
                out[f"touch_onsets.{la}-{lb}"] += p[f"onsets.{r}"]
                out[f"touch_offsets.{la}-{lb}"] += p[f"offsets.{r}"]
    return out


def _geometry(p: Any, last: Any, key: Any, a: int, b: int, s: int, steps: Any, spec: Any) -> None:
    snap = steps[s]
    scale = snap["scale"]
    if scale is None or a not in snap["positions"] or b not in snap["positions"]:
        return
    # a is the pair's first-seen track: orient the vertical relation as "a relative to b".
    xa, ya = (c / scale for c in snap["positions"][a])
    xb, yb = (c / scale for c in snap["positions"][b])
    dy = ya - yb
    vertical = 0 if dy < -spec.level else 2 if dy > spec.level else 1
    dist = math.hypot(xa - xb, ya - yb)
    states = {"vertical": vertical, "distance": int(dist < spec.near)}
    before = steps[s - 1]["positions"] if s > 0 else {}
    if a in before and b in before:
        (pa, qa), (pb, qb) = ((c / scale for c in before[t]) for t in (a, b))
        change = dist - math.hypot(pa - pb, qa - qb)
        moving = math.hypot(xa - pa, ya - qa) > spec.still and math.hypot(xb - pb, yb - qb) > (
            spec.still
        )
        still = spec.still
        states["motion"] = 0 if change < -still else 1 if change > still else 2 if moving else 3
    for kind, now in states.items():
        previous = last.get((key, kind))
        moves = p.setdefault(f"{kind}_moves", defaultdict(int))
        if previous is not None and previous != now:
            moves[(previous, now)] += 1
        last[(key, kind)] = now


def _path(track: int, steps: Any) -> tuple[Any, Any, float] | None:
    seen = [s["positions"][track] for s in steps if track in s["positions"]]
    if not seen:
        return None
    length = 0.0
    for a, b in itertools.pairwise(seen):
        length = _f32(length + math.hypot(b[0] - a[0], b[1] - a[1]))  # a float32 counter
    return seen[0], seen[-1], length
