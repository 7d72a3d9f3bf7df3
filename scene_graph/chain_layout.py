"""The event-chain state's layout: its named fields in one float32 vector, and the
relations' states (:mod:`scene_graph.chain` updates it, :mod:`scene_graph.chain_readout`
reads the features off it)."""

from __future__ import annotations

import numpy as np

VERTICAL = ("above", "level", "below")
DISTANCE = ("far", "near")
MOTION = ("closing", "apart", "together", "static")
UNKNOWN = -1.0
COUNTERS = ("onsets", "offsets", "in_contact", "initial", "at_start")
HEADER = ("seen", "steps", "has_scale", "scale")
SLOT = (
    "used",
    "id_hi",
    "id_lo",
    "cls",
    "alive",
    "has_pos",
    "x",
    "y",
    "births",
    "deaths",
    "late",
    "x0",
    "y0",
    "path",
    "placed",
    "born",
    "last_seen",
)

COLUMN = {name: i for i, name in enumerate(SLOT)}
DECAYED_SLOT = ("births", "deaths", "path")
"""The slot counters a decaying chain lets fade (its pair counters fade too)."""
PAIR_FIELDS = (
    *COUNTERS,
    "contact",
    "met",
    "first_touch",
    "vertical",
    "distance",
    "motion",
    "vertical_moves",
    "distance_moves",
    "motion_moves",
)
DECAYED_PAIR = (*COUNTERS, "vertical_moves", "distance_moves", "motion_moves")
RELATION_STATES = ("vertical", "distance", "motion")


def transitions(states: tuple[str, ...]) -> list[tuple[int, int]]:
    return [(a, b) for a in range(len(states)) for b in range(len(states)) if a != b]


def _transition_rows(count: int) -> np.ndarray:
    """Row of transition ``a → b`` (code ``a * count + b``) in a ``*_moves`` block."""
    rows = np.full(count * count, -1, dtype=np.int64)
    for row, (a, b) in enumerate(transitions(tuple(map(str, range(count))))):
        rows[a * count + b] = row
    return rows


MIRROR = [transitions(VERTICAL).index((2 - a, 2 - b)) for a, b in transitions(VERTICAL)]
TRANSITION_ROW = {n: _transition_rows(n) for n in (len(VERTICAL), len(DISTANCE), len(MOTION))}


class Layout:
    """Named views into one flat float32 state vector."""

    def __init__(self, fields: list[tuple[str, tuple[int, ...]]]) -> None:
        self._fields: list[tuple[str, slice, tuple[int, ...]]] = []
        offset = 0
        for name, shape in fields:
            size = int(np.prod(shape))
            self._fields.append((name, slice(offset, offset + size), shape))
            offset += size
        self.size = offset
        self._where = {name: place for name, place, _ in self._fields}
        self._shape = {name: shape for name, _, shape in self._fields}

    def views(self, state: np.ndarray) -> dict[str, np.ndarray]:
        return {name: state[where].reshape(shape) for name, where, shape in self._fields}

    def run_of(self, first: str, last: str) -> list[str]:
        """The fields from ``first`` to ``last``, in their order in the state."""
        names = list(self._where)
        return names[names.index(first) : names.index(last) + 1]

    def span(self, state: np.ndarray, first: str, last: str, width: int) -> np.ndarray:
        """One view [..., rows, width] of the fields from ``first`` to ``last`` (laid out in a
        run, each ``width`` wide) of one state or of states [N, size], so one operation
        reaches them all."""
        run = state[..., self._where[first].start : self._where[last].stop]
        return run.reshape(*state.shape[:-1], -1, width)

    def field(self, states: np.ndarray, name: str) -> np.ndarray:
        """One field's view of states [..., size]: [..., *shape]."""
        where = self._where[name]
        return states[..., where].reshape(*states.shape[:-1], *self._shape[name])

    def views_many(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """The same views of many states [N, size]: each field [N, *shape]."""
        n = len(states)
        return {name: states[:, where].reshape(n, *shape) for name, where, shape in self._fields}
