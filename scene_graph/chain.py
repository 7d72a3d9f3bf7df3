"""Event-chain featurization (family ``chain``): a fixed-size state folded over keyframes.

After the enriched semantic event chains of Ziaeetabar, Aksoy, Wörgötter and
Tamosiunaite (RAS 2018), a manipulation is read as the events between the
*roles* of the objects in it, not between their classes:

* **roles**: ``hand`` and ``tool`` by class (:class:`ChainSpec`); the
  ``manipulated`` object is the other object that a hand or tool has touched
  in most keyframes (ties to the earliest touched, then the first seen, then
  the class: never the order of a keyframe's lists); its ``support`` the
  object that has touched the manipulated one most (ties likewise); every
  other object is ``other``. Roles are read from the counters whenever the
  features are (:mod:`scene_graph.chain_readout`), so they always describe
  the whole prefix seen so far;
* **relations** of every pair of tracks at every keyframe: each spatial
  relation of the spec (touching …); and, where both carry a position, the
  vertical relation (above, level, below; image ``y`` points down), near or
  far, and the change since the previous keyframe (closing, apart, moving
  together, static). Positions are the nodes' ``x, y`` divided by one scale
  per sequence, the RMS spread about their centroid in the first keyframe
  with two positioned nodes, so pixels and metres, and any rescaling or
  shift, give the same relations;
* **features**, summed over the track pairs of each role pair: relation
  onsets and offsets, keyframes in contact, contact at the pair's first
  keyframe and at the sequence's, the pairs in contact now, transitions of
  each geometric relation and the pairs in each state now; per role: tracks,
  tracks alive, births, deaths, tracks first seen after the first keyframe,
  tracks gone, and where its objects went (mean net ``dx, dy`` and path, in
  units of the scale); and, when the spec names object classes, the classes
  present per role and touch onsets and offsets per class pair.

The state is one float32 vector (:attr:`ChainFeaturizer.state_size`, laid out
by :mod:`scene_graph.chain_layout`): per track slot its id, class, presence,
first and last position and path; per slot pair the last relations and the
counters. It keeps positions as float32, so an origin far outside the scene
costs digits. :meth:`ChainFeaturizer.step` updates it in
O(pairs) per keyframe; a context chain is a second row of the same layout,
stepped with the first (the two differ only in how fast their counters fade),
and read with it as one batch. A keyframe equal to the previous one changes
nothing, so a keyframe sent twice is an event of nothing.
"""

from __future__ import annotations

from collections.abc import Sequence as SequenceOf

import numpy as np

from scene_graph.chain_layout import (
    COLUMN,
    DECAYED_PAIR,
    DECAYED_SLOT,
    DISTANCE,
    HEADER,
    MOTION,
    PAIR_FIELDS,
    RELATION_STATES,
    SLOT,
    TRANSITION_ROW,
    UNKNOWN,
    VERTICAL,
    Layout,
    transitions,
)
from scene_graph.chain_readout import ChainReadout
from scene_graph.chain_spec import ROLES, ChainSpec
from scene_graph.schema import Keyframe
from scene_graph.spec import FeaturizationError

DECAYED_PAIR_RUNS = (("onsets", "at_start"), ("vertical_moves", "motion_moves"))
"""The pair counters that fade (:data:`DECAYED_PAIR`), as runs of the layout."""
FADED = np.float32(1e-3)
"""A decayed counter below this is zero."""

__all__ = ["DISTANCE", "MOTION", "UNKNOWN", "VERTICAL", "ChainFeaturizer"]


class ChainFeaturizer(ChainReadout):
    """The state, its update, and the features read from it, for one :class:`ChainSpec`."""

    state_size: int

    def __init__(self, spec: ChainSpec) -> None:
        self.spec = spec
        k = spec.max_tracks
        r = len(spec.relations)
        self._pairs = np.triu_indices(k, 1)
        p = len(self._pairs[0])
        self._pair_of = np.full((k, k), -1, dtype=np.int64)
        self._pair_of[self._pairs] = np.arange(p)
        self._pair_of[self._pairs[1], self._pairs[0]] = np.arange(p)
        self._class = {label: i for i, label in enumerate(spec.object_labels)}
        self._relation = {name: i for i, name in enumerate(spec.relations)}
        self._null = set(spec.null_relations)
        hand = [self._class[label] for label in spec.hand_labels]
        tool = [self._class[label] for label in spec.tool_labels]
        self._fixed_role = np.full(len(spec.object_labels) + 1, -1, dtype=np.int64)
        self._fixed_role[hand] = ROLES.index("hand")
        self._fixed_role[tool] = ROLES.index("tool")
        self._layout = Layout(
            [
                ("header", (len(HEADER),)),
                ("slots", (k, len(SLOT))),
                ("contact", (r, p)),  # in contact at the last keyframe both were seen
                ("onsets", (r, p)),
                ("offsets", (r, p)),
                ("in_contact", (r, p)),  # keyframes in contact
                ("initial", (r, p)),  # in contact at the pair's first keyframe together
                ("at_start", (r, p)),  # in contact at the sequence's first keyframe
                ("met", (p,)),  # the pair has been seen together
                ("first_touch", (p,)),  # 1 + step of the first contact of any relation
                ("vertical", (p,)),  # last known state (index of VERTICAL), or UNKNOWN
                ("distance", (p,)),
                ("motion", (p,)),
                ("vertical_moves", (len(transitions(VERTICAL)), p)),
                ("distance_moves", (len(transitions(DISTANCE)), p)),
                ("motion_moves", (len(transitions(MOTION)), p)),
            ]
        )
        runs = [self._layout.run_of(first, last) for first, last in DECAYED_PAIR_RUNS]
        if [name for run in runs for name in run] != list(DECAYED_PAIR):
            raise RuntimeError(f"the fading runs {runs} are not the counters {DECAYED_PAIR}")
        self._own_size = self._layout.size
        self._context: ChainFeaturizer | None = (
            None
            if spec.context_decay is None
            else ChainFeaturizer(
                spec.model_copy(update={"decay": spec.context_decay, "context_decay": None})
            )
        )
        context_size = 0 if self._context is None else int(self._context.state_size)
        decays = [spec.decay] + ([] if spec.context_decay is None else [spec.context_decay])
        self._decays = np.array(decays, dtype=np.float32)  # one per chain the state holds
        self.state_size = self._own_size + context_size
        self._role_pairs = [(a, b) for a in range(len(ROLES)) for b in range(a, len(ROLES))]
        self._role_pair_index = np.zeros((len(ROLES), len(ROLES)), dtype=np.int64)
        for i, (a, b) in enumerate(self._role_pairs):
            self._role_pair_index[a, b] = self._role_pair_index[b, a] = i
        c = len(spec.object_labels)
        self._class_pairs = [(a, b) for a in range(c) for b in range(a, c)]
        self._class_pair_index = np.zeros((c, c), dtype=np.int64)
        for i, (a, b) in enumerate(self._class_pairs):
            self._class_pair_index[a, b] = self._class_pair_index[b, a] = i
        self.feature_names = self._names()
        if self._context is not None:
            self.feature_names += [f"context.{n}" for n in self._context.feature_names]
        self.num_features = len(self.feature_names)

    # -- the state ---------------------------------------------------------------------

    def initial_state(self) -> np.ndarray:
        state = np.zeros(self._own_size, dtype=np.float32)
        views = self._layout.views(state)
        for name in RELATION_STATES:
            views[name][:] = UNKNOWN
        views["slots"][:, SLOT.index("cls")] = UNKNOWN
        if self._context is not None:
            return np.concatenate([state, self._context.initial_state()])
        return state

    def check_state(self, state: np.ndarray, where: str = "state") -> None:
        if state.shape != (self.state_size,) or state.dtype != np.float32:
            raise ValueError(
                f"{where}: a {state.dtype} state of shape {state.shape}, expected "
                f"float32 [{self.state_size}]"
            )

    def step(self, state: np.ndarray, keyframe: Keyframe) -> np.ndarray:
        """The state after ``keyframe`` (a new array); FeaturizationError for a bad keyframe."""
        self.check_state(state)
        chains = state.reshape(len(self._decays), self._own_size)
        return self._step_chains(chains, keyframe).reshape(-1)

    def features(self, state: np.ndarray) -> np.ndarray:
        """The feature vector [F] float32 of the prefix the state has read."""
        self.check_state(state)
        return self.features_many(state[None])[0]

    def features_many(self, states: np.ndarray) -> np.ndarray:
        """The features [N, F] of N states [N, state_size], read in one pass; each row is
        what :meth:`features` gives for that state alone."""
        if states.ndim != 2 or states.shape[1] != self.state_size or states.dtype != np.float32:
            raise ValueError(
                f"states: {states.dtype} of shape {states.shape}, expected "
                f"float32 [N, {self.state_size}]"
            )
        # The chains read as one batch (their layouts are one; only their fading differs).
        chains = len(self._decays)
        rows = self._features(states.reshape(len(states) * chains, self._own_size))
        return rows.reshape(len(states), self.num_features)

    @property
    def own_size(self) -> int:
        """The size of one chain's row (the state holds one per chain)."""
        return self._own_size

    @property
    def chains(self) -> int:
        """The chains the state holds: 1, or 2 with a context chain."""
        return len(self._decays)

    def read_rows(self, rows: np.ndarray) -> np.ndarray:
        """The features [M, own features] of M chain rows [M, own_size], each row read as
        alone, whatever chain of whatever state of this layout it is (reading does not
        depend on how a chain fades)."""
        return self._features(rows)

    def _step_chains(self, state: np.ndarray, keyframe: Keyframe) -> np.ndarray:
        """Both chains (the first, and the context chain where there is one) after the
        keyframe, [C, own size]. They differ only in how fast their counters fade: the slots,
        the relations and every event are the same, so they are found once (from the first
        chain's row) and written to every row."""
        new = state.copy()
        v = self._layout.views_many(new)
        header, slots = v["header"], v["slots"]
        seen = slots[0]  # what every chain holds alike
        index = int(header[0, HEADER.index("seen")])
        header[:, HEADER.index("seen")] += 1
        present, classes, positions, contact = self._read(keyframe, v, index)
        alive = seen[:, SLOT.index("alive")] > 0
        has_pos = ~np.isnan(positions[:, 0])
        if self._unchanged(v, present, positions, has_pos, contact, alive):
            return new
        steps = int(header[0, HEADER.index("steps")])
        header[:, HEADER.index("steps")] += 1
        self._update_scale(header, positions[present & has_pos])

        col = COLUMN
        self._fade(new, v)
        slots[:, present, col["last_seen"]] = steps
        if steps > 0:
            slots[..., col["births"]] += present & ~alive
            slots[..., col["deaths"]] += alive & ~present
        unseen = present & (seen[:, col["cls"]] < 0)
        slots[:, unseen, col["cls"]] = classes[unseen]

        # Only the pairs seen together now change: the others keep their last relations.
        i, j = self._pairs
        together = np.flatnonzero(present[i] & present[j])
        ti, tj = i[together], j[together]
        first = v["met"][0, together] == 0
        v["met"][:, together] = 1
        touching = np.zeros(len(together), dtype=bool)
        for r in range(len(self.spec.relations)):
            now = contact[r, ti, tj]
            before = v["contact"][0, r, together] > 0
            v["onsets"][:, r, together] += now & ~before
            v["offsets"][:, r, together] += before & ~now
            v["in_contact"][:, r, together] += now
            v["initial"][:, r, together] += first & now
            if steps == 0:
                v["at_start"][:, r, together] += now
            v["contact"][:, r, together] = now
            touching |= now
        new_touch = together[touching & (v["first_touch"][0, together] == 0)]
        v["first_touch"][:, new_touch] = steps + 1

        if self.spec.positions and bool(header[0, HEADER.index("has_scale")]):
            scale = float(header[0, HEADER.index("scale")])
            was_pos = alive & (seen[:, col["has_pos"]] > 0)
            last = np.stack([seen[:, col["x"]], seen[:, col["y"]]], axis=1).astype(np.float64)
            measured = together[has_pos[ti] & has_pos[tj]]
            self._geometry(v, measured, was_pos, positions, last, scale)

        slots[..., col["alive"]] = present
        slots[..., col["has_pos"]] = present & has_pos
        moved = present & has_pos
        placed = moved & (seen[:, col["placed"]] == 0)
        slots[:, placed, col["x0"]] = positions[placed, 0]
        slots[:, placed, col["y0"]] = positions[placed, 1]
        slots[:, placed, col["placed"]] = 1
        path = slots[..., col["path"]]
        again = moved & ~placed & (path >= 0)
        last_xy = seen[:, [col["x"], col["y"]]].astype(np.float64)
        step_len = np.hypot(*(positions.astype(np.float64) - last_xy).T)
        slots[..., col["path"]] = np.where(again, path + step_len, path)
        slots[:, moved, col["x"]] = positions[moved, 0]
        slots[:, moved, col["y"]] = positions[moved, 1]
        if self.spec.forget_after is not None:
            absent = (seen[:, col["used"]] > 0) & ~present
            gone = absent & (steps - seen[:, col["last_seen"]] >= self.spec.forget_after)
            for slot in np.flatnonzero(gone):
                self._release(v, int(slot))
        return new

    def _fade(self, state: np.ndarray, v: dict[str, np.ndarray]) -> None:
        """Every event counter of a chain that fades times its ``decay``; where a track
        started drifts to where it is, so its net motion too is that of the recent
        keyframes."""
        fading = np.flatnonzero(self._decays < 1)
        if not len(fading):
            return
        every = len(fading) == len(self._decays)
        rows = slice(None) if every else fading  # a plain slice keeps the views views
        rate = self._decays[fading][:, None]
        p = len(self._pairs[0])
        for first, last in DECAYED_PAIR_RUNS:
            # (a pair never seen together holds zeros, which fade to themselves)
            counters = self._layout.span(state[rows], first, last, p)
            counters *= rate[:, :, None]
            counters[counters < FADED] = 0  # gone, not a denormal that keeps the state dense
            if not every:
                self._layout.span(state, first, last, p)[fading] = counters
        slots = v["slots"]
        col = COLUMN
        for name in DECAYED_SLOT:
            value = slots[rows, :, col[name]] * rate
            if name != "path":  # a length in the sequence's units: no threshold fits them all
                value[value < FADED] = 0
            slots[rows, :, col[name]] = value
        placed = slots[0, :, col["placed"]] > 0
        for start, now in (("x0", "x"), ("y0", "y")):
            was = slots[rows, :, col[start]]
            blend = rate * was + (1 - rate) * slots[rows, :, col[now]]
            slots[rows, :, col[start]] = np.where(placed, blend, was)

    def _release(self, v: dict[str, np.ndarray], slot: int) -> None:
        """Let a track go: its slot and every counter of its pairs back to the initial state,
        in every chain."""
        slots = v["slots"]
        slots[:, slot] = 0
        slots[:, slot, COLUMN["cls"]] = UNKNOWN
        pairs = self._pair_of[slot]
        pairs = pairs[pairs >= 0]
        for name in PAIR_FIELDS:
            v[name][..., pairs] = UNKNOWN if name in RELATION_STATES else 0

    def _free_slot(self, v: dict[str, np.ndarray], taken: np.ndarray, where: str) -> int:
        """The lowest unused slot; when every slot is used, the one whose track has been gone
        longest (its history let go); a keyframe holding more tracks than slots is refused."""
        slots = v["slots"][0]
        col = COLUMN
        unused = np.flatnonzero(slots[:, col["used"]] == 0)
        if len(unused):
            return int(unused[0])
        candidates = np.flatnonzero(~taken)
        if not len(candidates):
            k = self.spec.max_tracks
            raise FeaturizationError(where, f"more than {k} tracks in one keyframe (max_tracks)")
        oldest = candidates[np.argmin(slots[candidates, col["last_seen"]])]  # the first of equals
        self._release(v, int(oldest))
        return int(oldest)

    def _read(
        self, keyframe: Keyframe, v: dict[str, np.ndarray], index: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Slots present, their classes, positions (NaN if none), contacts [R, K, K]."""
        k = self.spec.max_tracks
        col = COLUMN
        slots = v["slots"]  # [C, K, fields]: every chain holds the same tracks
        seen = slots[0]
        present = np.zeros(k, dtype=bool)
        classes = np.full(k, UNKNOWN, dtype=np.float32)
        positions = np.full((k, 2), np.nan, dtype=np.float32)
        used = seen[:, col["used"]] > 0
        ids = seen[:, col["id_hi"]].astype(np.int64) * 65536 + seen[:, col["id_lo"]]
        slot_of = {int(ids[s]): int(s) for s in np.flatnonzero(used)}
        # A slot whose track this keyframe shows is never the one given to a new track.
        kept = np.zeros(k, dtype=bool)
        kept[[slot_of[node.id] for node in keyframe.nodes if node.id in slot_of]] = True
        for n, node in enumerate(keyframe.nodes):
            where = f"keyframes[{index}].nodes[{n}]"
            cls = self._class.get(node.label)
            if cls is None:
                raise FeaturizationError(
                    f"{where}.label",
                    f"unknown object label {node.label!r}",
                    list(self.spec.object_labels),
                )
            slot = slot_of.get(node.id)
            if slot is None:
                slot = self._free_slot(v, present | kept, f"{where}.id")
                slot_of = {t: s for t, s in slot_of.items() if s != slot}
                slot_of[node.id] = slot
                slots[:, slot, col["used"]] = 1
                slots[:, slot, col["id_hi"]] = node.id // 65536
                slots[:, slot, col["id_lo"]] = node.id % 65536
                slots[:, slot, col["late"]] = float(index > 0)
                slots[:, slot, col["born"]] = index
            present[slot] = True
            classes[slot] = cls
            if self.spec.positions and node.position is not None:
                positions[slot] = node.position[:2]
        contact = np.zeros((len(self.spec.relations), k, k), dtype=bool)
        for e, edge in enumerate(keyframe.edges):
            if edge.relation in self._null:
                continue
            r = self._relation.get(edge.relation)
            if r is None:
                raise FeaturizationError(
                    f"keyframes[{index}].edges[{e}].relation",
                    f"unknown relation {edge.relation!r}",
                    list(self.spec.relations) + list(self.spec.null_relations),
                )
            a, b = slot_of[edge.source], slot_of[edge.target]
            contact[r, a, b] = contact[r, b, a] = True
        return present, classes, positions, contact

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
        was_pos: np.ndarray,
        positions: np.ndarray,
        last: np.ndarray,
        scale: float,
    ) -> None:
        """The geometric relations of the ``measured`` pairs (indices: both present and
        positioned now), and their transitions since the pair was last measured."""
        i, j = self._pairs[0][measured], self._pairs[1][measured]
        xy = positions.astype(np.float64) / scale
        before = last / scale
        delta = xy[i] - xy[j]
        dy = delta[:, 1]
        vertical = np.where(dy < -self.spec.level, 0, np.where(dy > self.spec.level, 2, 1))
        dist = np.hypot(delta[:, 0], delta[:, 1])
        distance = (dist < self.spec.near).astype(np.int64)
        both_before = was_pos[i] & was_pos[j]
        old = before[i] - before[j]
        change = dist - np.hypot(old[:, 0], old[:, 1])
        step = np.hypot(*(xy - before).T)
        moving = (step[i] > self.spec.still) & (step[j] > self.spec.still)
        motion = np.where(
            change < -self.spec.still,
            0,
            np.where(change > self.spec.still, 1, np.where(moving, 2, 3)),
        )
        for name, states, now, valid in (
            ("vertical", VERTICAL, vertical, None),  # None: every measured pair
            ("distance", DISTANCE, distance, None),
            ("motion", MOTION, motion, both_before),
        ):
            before_now = v[name][0, measured].astype(np.int64)
            moved = (before_now >= 0) & (before_now != now)
            changed = np.flatnonzero(moved if valid is None else valid & moved)
            if len(changed):
                code = before_now[changed] * len(states) + now[changed]
                v[f"{name}_moves"][:, TRANSITION_ROW[len(states)][code], measured[changed]] += 1
            if valid is None:
                v[name][:, measured] = now
            else:
                v[name][:, measured[valid]] = now[valid]

    def sequence_states(self, keyframes: SequenceOf[Keyframe]) -> np.ndarray:
        """The state after each keyframe, [T, state_size] float32."""
        state = self.initial_state()
        states = []
        for keyframe in keyframes:
            state = self.step(state, keyframe)
            states.append(state)
        if not states:
            return np.zeros((0, self.state_size), dtype=np.float32)
        return np.stack(states)

    def sequence_features(self, keyframes: SequenceOf[Keyframe]) -> np.ndarray:
        """The features after each keyframe, [T, F] float32."""
        states = self.sequence_states(keyframes)
        if not len(states):
            return np.zeros((0, self.num_features), dtype=np.float32)
        return self.features_many(states)

    def steps_of(self, states: np.ndarray) -> np.ndarray:
        """How many keyframes moved the chain, int64 [N], of states [N, state_size]: a
        keyframe that repeats the one before is read but moves nothing."""
        header = self._layout.field(states[:, : self._own_size], "header")
        return header[:, HEADER.index("steps")].astype(np.int64)

    def fresh(self, states: np.ndarray) -> np.ndarray:
        """Which keyframes of one sequence moved the chain, bool [T], of its states
        [T, state_size] after each keyframe."""
        steps = self.steps_of(states)
        return np.diff(steps, prepend=0) > 0

    def restarted(self, states: np.ndarray) -> np.ndarray:
        """No keyframe restarts a chain without a segment chain (``segment_chain.py``)."""
        return np.zeros(len(states), dtype=bool)

    def slots_of(self, state: np.ndarray) -> np.ndarray:
        """The tracks' slots [max_tracks, len(SLOT)] of a state (its first chain's)."""
        return self._layout.field(state[: self._own_size], "slots")
