"""Stepping the event-chain state by one keyframe: the write side of
:class:`~scene_graph.chain.ChainFeaturizer`, which builds the tables it writes with.

A state holds rows of one layout: the spec's chains (the first, and a context chain
that fades slower), and, for a segment chain (:mod:`scene_graph.segment_chain`), one
row that restarts where the scene's tracks turn over. The rows share what a keyframe
says: which slot holds which track (a slot holds one track in every row that holds
it), the pairs seen together, the relations now and the sequence's scale. They are
found once, in one pass over the keyframe, and every row is updated with them in the
same array operations; each row keeps its own history (how fast its counters fade,
the keyframes it has read since it started, what each of its pairs last was). Which
row holds which track is :mod:`scene_graph.chain_tracks`.
"""

from __future__ import annotations

import numpy as np

from scene_graph.chain_layout import (
    COLUMN,
    COUNTERS,
    DECAYED_SLOT,
    DISTANCE,
    HEADER,
    MOTION,
    TRANSITION_ROW,
    VERTICAL,
)
from scene_graph.chain_spec import ROLES
from scene_graph.chain_tracks import ALL, ChainTracks
from scene_graph.schema import Keyframe
from scene_graph.turnover import Turnover

DECAYED_PAIR_RUNS = (("onsets", "at_start"), ("vertical_moves", "motion_moves"))
"""The pair counters that fade (:data:`DECAYED_PAIR`), as runs of the layout."""
FADED = np.float32(1e-3)
"""A decayed counter below this is zero."""
HAND = ROLES.index("hand")
if DECAYED_SLOT != ("births", "deaths", "path") or COLUMN["deaths"] != COLUMN["births"] + 1:
    raise RuntimeError(f"the fading slot counters {DECAYED_SLOT} are not the ones _fade reads")
if COUNTERS != ("onsets", "offsets", "in_contact", "initial", "at_start"):
    raise RuntimeError(f"the pair counters {COUNTERS} are not the events _step_chains writes")


class ChainUpdate(ChainTracks):
    """The step of a state's rows; the tables are the featurizer's."""

    _pairs: tuple[np.ndarray, np.ndarray]
    _decays: np.ndarray
    _initial_row: np.ndarray
    _fading: np.ndarray  # the chains that fade (decay < 1)
    _fixed_role: np.ndarray  # each class's role when its class fixes one, else -1

    def _step_chains(
        self, state: np.ndarray, keyframe: Keyframe, turnover: Turnover | None = None
    ) -> np.ndarray:
        """The rows [R, own size] after the keyframe (a new array): the spec's chains, then,
        with ``turnover``, a segment row, started afresh first where the keyframe turns the
        tracks over."""
        new = state.copy()
        v = self._layout.views_many(new)
        header, slots = v["header"], v["slots"]
        col = COLUMN
        chains = len(self._decays)
        index = int(header[0, HEADER.index("seen")])  # the sequence's: the first row never restarts
        row_index = header[:, HEADER.index("seen")].astype(np.int64)
        header[:, HEADER.index("seen")] += 1
        was_alive = slots[0, :, col["alive"]] > 0
        present, classes, positions, contact, ids, new_tracks = self._read(
            keyframe, v, index, turnover is not None
        )
        has_pos = ~np.isnan(positions[:, 0])
        if self._unchanged(v, present, positions, has_pos, contact, was_alive):
            return new
        if turnover is not None:
            gone = was_alive & (~present | new_tracks)
            hand_seen = not turnover.reads_hands or bool(
                np.any(self._fixed_role[classes[present].astype(np.int64)] == HAND)
            )
            if turnover.counts_hold(int(new_tracks.sum()), int(gone.sum()), hand_seen):
                self._restart(new[chains], header[0])
                row_index[chains] = 0
        if new_tracks.any() or turnover is not None:
            self._assign(slots, present, ids, row_index)
        steps = header[:, HEADER.index("steps")].astype(np.int64)
        header[:, HEADER.index("steps")] += 1
        self._update_scale(header, positions[present & has_pos])

        self._fade(new, v)
        alive = slots[..., col["alive"]] > 0  # [R, K]: a restarted row has seen nothing yet
        slots[:, present, col["last_seen"]] = steps[:, None]
        counted = (steps > 0)[:, None]
        slots[..., col["births"]] += present & ~alive & counted
        slots[..., col["deaths"]] += alive & ~present & counted
        unseen = present & (slots[..., col["cls"]] < 0)
        slots[..., col["cls"]] = np.where(unseen, classes, slots[..., col["cls"]])

        # Only the pairs seen together now change: the others keep their last relations.
        i, j = self._pairs
        together = (present[i] & present[j]).nonzero()[0]
        ti, tj = i[together], j[together]
        first = v["met"][:, together] == 0  # [R, n]
        v["met"][:, together] = 1
        relations = len(self.spec.relations)
        now = contact[:, ti, tj]  # [r, n]
        before = v["contact"][:, :, together] > 0  # [R, r, n]
        # The counters (COUNTERS: onsets, offsets, in contact, initial, at start) are one run
        # of the layout, each [r, P]: one update reaches them all.
        counters = self._layout.span(new, "onsets", "at_start", len(i))
        events = np.empty((len(new), len(COUNTERS), relations, len(together)), dtype=bool)
        events[:, 0] = now & ~before
        events[:, 1] = before & ~now
        events[:, 2] = now
        events[:, 3] = first[:, None] & now
        events[:, 4] = now & (steps == 0)[:, None, None]
        counters[:, :, together] += events.reshape(
            len(new), len(COUNTERS) * relations, len(together)
        )
        v["contact"][:, :, together] = now
        touching = now.any(axis=0)
        touched = v["first_touch"][:, together]
        first_touch = touching & (touched == 0)
        v["first_touch"][:, together] = np.where(first_touch, steps[:, None] + 1, touched)

        here = positions.astype(np.float64)
        last = last_xy(slots)  # [R, K, 2]: each row's tracks before the keyframe
        if self.spec.positions and bool(header[0, HEADER.index("has_scale")]):
            scale = float(header[0, HEADER.index("scale")])
            measured = together[has_pos[ti] & has_pos[tj]]
            self._geometry(v, measured, here, last, scale, turnover is not None)

        slots[..., col["alive"]] = present
        slots[..., col["has_pos"]] = present & has_pos
        moved = present & has_pos
        placed = moved & (slots[..., col["placed"]] == 0)  # [R, K]
        start = slots[..., col["x0"] : col["y0"] + 1]
        slots[..., col["x0"] : col["y0"] + 1] = np.where(placed[..., None], positions, start)
        slots[..., col["placed"]] += placed
        path = slots[..., col["path"]]
        again = moved & ~placed & (path >= 0)
        step = here - last
        slots[..., col["path"]] = np.where(again, path + np.hypot(step[..., 0], step[..., 1]), path)
        slots[:, moved, col["x"] : col["y"] + 1] = positions[moved]
        if self.spec.forget_after is not None:
            absent = (slots[0, :, col["used"]] > 0) & ~present
            gone_long = absent & (
                steps[0] - slots[0, :, col["last_seen"]] >= self.spec.forget_after
            )
            for slot in gone_long.nonzero()[0]:
                self._release(v, int(slot), slice(0, chains))
        return new

    def _restart(self, row: np.ndarray, sequence: np.ndarray) -> None:
        """A segment row starts afresh: nothing read yet but this keyframe (its ``seen`` is
        counted), in the sequence's scale."""
        row[:] = self._initial_row
        header = self._layout.field(row, "header")
        for name in ("has_scale", "scale"):
            header[HEADER.index(name)] = sequence[HEADER.index(name)]
        header[HEADER.index("seen")] = 1

    def _fade(self, state: np.ndarray, v: dict[str, np.ndarray]) -> None:
        """Every event counter of a chain that fades times its ``decay``; where a track
        started drifts to where it is, so its net motion too is that of the recent
        keyframes."""
        fading = self._fading
        if not len(fading):
            return
        every = len(fading) == len(self._decays)
        rows = slice(0, len(fading)) if every else fading  # a plain slice keeps the views views
        rate = self._decays[fading][:, None]
        p = len(self._pairs[0])
        # Only the pairs seen together: the others hold zeros, which fade to themselves.
        met = np.flatnonzero(v["met"][0])
        for first, last in DECAYED_PAIR_RUNS if len(met) else ():
            whole = self._layout.span(state, first, last, p)  # [R, counters, P]
            index = (rows, ALL, met) if every else np.ix_(fading, np.arange(whole.shape[1]), met)
            counters = whole[index] * rate[:, :, None]
            np.putmask(counters, counters < FADED, 0)  # gone, not a denormal kept dense
            whole[index] = counters
        slots = v["slots"]
        col = COLUMN
        rate = rate[:, :, None]  # [F, 1, 1]: over slots and their columns
        births, deaths = col["births"], col["deaths"]
        counts = slots[rows, :, births : deaths + 1] * rate
        np.putmask(counts, counts < FADED, 0)
        slots[rows, :, births : deaths + 1] = counts
        # (a path is a length in the sequence's units: no threshold fits them all)
        slots[rows, :, col["path"]] = slots[rows, :, col["path"]] * rate[..., 0]
        placed = (slots[0, :, col["placed"]] > 0)[:, None]
        was = slots[rows, :, col["x0"] : col["y0"] + 1]
        blend = rate * was + (1 - rate) * slots[rows, :, col["x"] : col["y"] + 1]
        slots[rows, :, col["x0"] : col["y0"] + 1] = np.where(placed, blend, was)

    def _unchanged(
        self,
        v: dict[str, np.ndarray],
        present: np.ndarray,
        positions: np.ndarray,
        has_pos: np.ndarray,
        contact: np.ndarray,
        alive: np.ndarray,
    ) -> bool:
        """The keyframe is the previous one again: the same tracks, positions and contacts
        (a track keeps the class it was first seen with, so its label is not compared)."""
        slots, header = v["slots"][0], v["header"][0]
        col = COLUMN
        if header[HEADER.index("steps")] == 0 or not np.array_equal(present, alive):
            return False
        if not np.array_equal(has_pos[present], slots[present, col["has_pos"]] > 0):
            return False
        last = slots[:, [col["x"], col["y"]]]
        if not np.array_equal(positions[present & has_pos], last[present & has_pos]):
            return False
        i, j = self._pairs
        together = present[i] & present[j]
        return all(
            np.array_equal(contact[r][i, j][together], v["contact"][0, r][together] > 0)
            for r in range(len(self.spec.relations))
        )

    def _update_scale(self, header: np.ndarray, positioned: np.ndarray) -> None:
        if not self.spec.positions or header[0, HEADER.index("has_scale")] or len(positioned) < 2:
            return
        xy = positioned.astype(np.float64)
        spread = float(np.sqrt(np.mean(np.sum((xy - xy.mean(axis=0)) ** 2, axis=1))))
        if spread > 0 and np.isfinite(spread):
            header[:, HEADER.index("has_scale")] = 1
            header[:, HEADER.index("scale")] = spread

    def _geometry(
        self,
        v: dict[str, np.ndarray],
        measured: np.ndarray,
        here: np.ndarray,
        last: np.ndarray,
        scale: float,
        apart: bool,
    ) -> None:
        """The geometric relations of the ``measured`` pairs (indices: both present and
        positioned now; ``here`` [K, 2] the keyframe's positions), and each row's transitions
        since it last measured the pair (``last`` [R, K, 2] and the slots: each row's tracks
        before the keyframe). Rows not ``apart`` agree on their tracks and relations: the
        first speaks for all."""
        col = COLUMN
        slots = v["slots"] if apart else v["slots"][:1]
        i, j = self._pairs[0][measured], self._pairs[1][measured]
        xy = here / scale
        delta = xy[i] - xy[j]
        dy = delta[:, 1]
        vertical = np.where(dy < -self.spec.level, 0, np.where(dy > self.spec.level, 2, 1))
        dist = np.hypot(delta[:, 0], delta[:, 1])
        distance = (dist < self.spec.near).astype(np.int64)
        was_pos = (slots[..., col["alive"]] > 0) & (slots[..., col["has_pos"]] > 0)  # [R, K]
        before = last[: len(slots)] / scale
        both_before = was_pos[:, i] & was_pos[:, j]  # [R, m]
        old = before[:, i] - before[:, j]
        change = dist - np.hypot(old[..., 0], old[..., 1])
        moved = xy - before
        step = np.hypot(moved[..., 0], moved[..., 1])  # [R, K]
        moving = (step[:, i] > self.spec.still) & (step[:, j] > self.spec.still)
        motion = np.where(
            change < -self.spec.still,
            0,
            np.where(change > self.spec.still, 1, np.where(moving, 2, 3)),
        )
        for name, states, now, valid in (
            ("vertical", VERTICAL, vertical, None),  # None: every measured pair; [m]: every row
            ("distance", DISTANCE, distance, None),
            ("motion", MOTION, motion, both_before),  # [R, m]
        ):
            last_state = v[name][: len(slots), measured]
            before_now = last_state.astype(np.int64)
            changed = (before_now >= 0) & (before_now != now)
            if valid is not None:
                changed &= valid
            rows, pairs = changed.nonzero()
            if len(rows):
                to = now[pairs] if now.ndim == 1 else now[rows, pairs]
                code = before_now[rows, pairs] * len(states) + to
                where = rows if apart else ALL
                v[f"{name}_moves"][where, TRANSITION_ROW[len(states)][code], measured[pairs]] += 1
            v[name][:, measured] = now if valid is None else np.where(valid, now, last_state)


def last_xy(slots: np.ndarray) -> np.ndarray:
    """Each row's last positions [R, K, 2] (float64) of its tracks."""
    return slots[..., COLUMN["x"] : COLUMN["y"] + 1].astype(np.float64)
