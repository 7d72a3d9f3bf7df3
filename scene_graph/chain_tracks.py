"""Which slot holds which track, in each row of an event-chain state (the rows of
:mod:`scene_graph.chain_update`).

A slot holds one track in every row that holds it. The chains of a spec hold the
same tracks; a chain that lets a track go (``forget_after``) frees its slot for the
next new track. A segment row never lets a track of its segment go, so a track that
comes back returns to its slot; it lets go of all of them where it restarts, and
takes the keyframe's tracks anew. A new track takes the lowest slot no row holds
while there is one.
"""

from __future__ import annotations

import numpy as np

from scene_graph.chain_layout import COLUMN, PAIR_FIELDS, RELATION_STATES, UNKNOWN, Layout
from scene_graph.chain_spec import ChainSpec
from scene_graph.schema import Keyframe
from scene_graph.spec import FeaturizationError

ALL = slice(None)


class ChainTracks:
    """The slots of a state's rows; the tables are the featurizer's."""

    spec: ChainSpec
    _layout: Layout
    _pair_of: np.ndarray
    _class: dict[str, int]
    _relation: dict[str, int]
    _null: set[str]

    def _read(
        self, keyframe: Keyframe, v: dict[str, np.ndarray], index: int, apart: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Slots present, their classes, positions (NaN if none), contacts [R, K, K], the
        track id each present slot holds, and the slots whose track the first row did not
        hold before (new to it). ``apart``: rows may hold different tracks (a segment row
        keeps the tracks its chains let go; it lets go of those gone at its start)."""
        k = self.spec.max_tracks
        col = COLUMN
        slots = v["slots"]  # [R, K, fields]
        present = np.zeros(k, dtype=bool)
        classes = np.full(k, UNKNOWN, dtype=np.float32)
        positions = np.full((k, 2), np.nan, dtype=np.float32)
        ids = np.zeros(k, dtype=np.int64)
        holding = slots if apart else slots[:1]
        used = holding[..., col["used"]] > 0
        held = used.any(axis=0)
        row_ids = holding[..., col["id_hi"]].astype(np.int64) * 65536 + holding[..., col["id_lo"]]
        slot_ids = np.where(used, row_ids, -1).max(axis=0)
        slot_of = {int(slot_ids[s]): int(s) for s in np.flatnonzero(held)}
        new_tracks = np.zeros(k, dtype=bool)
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
                new_tracks[slot] = True
            elif not used[0, slot]:
                new_tracks[slot] = True  # back after the first row let it go
            present[slot] = True
            ids[slot] = node.id
            classes[slot] = cls
            if self.spec.positions and node.position is not None:
                positions[slot] = node.position[:2]
        contact = np.zeros((len(self.spec.relations), k, k), dtype=bool)
        null, relation = self._null, self._relation
        # (most edges of a scene graph are of a null relation: skipped in one pass)
        live = [(e, edge) for e, edge in enumerate(keyframe.edges) if edge.relation not in null]
        for e, edge in live:
            r = relation.get(edge.relation)
            if r is None:
                raise FeaturizationError(
                    f"keyframes[{index}].edges[{e}].relation",
                    f"unknown relation {edge.relation!r}",
                    list(self.spec.relations) + list(self.spec.null_relations),
                )
            a, b = slot_of[edge.source], slot_of[edge.target]
            contact[r, a, b] = contact[r, b, a] = True
        return present, classes, positions, contact, ids, new_tracks

    def _assign(
        self, slots: np.ndarray, present: np.ndarray, ids: np.ndarray, row_index: np.ndarray
    ) -> None:
        """Each row that does not hold a present track yet takes it in its slot: first seen
        at the row's keyframe ``row_index``."""
        col = COLUMN
        missing = present & (slots[..., col["used"]] == 0)  # [R, K]
        if not missing.any():
            return
        for name, value in (
            ("used", np.float32(1)),
            ("id_hi", ids // 65536),
            ("id_lo", ids % 65536),
            ("late", (row_index > 0)[:, None]),
            ("born", row_index[:, None]),
        ):
            slots[..., col[name]] = np.where(missing, value, slots[..., col[name]])

    def _release(self, v: dict[str, np.ndarray], slot: int, rows: slice = ALL) -> None:
        """Let a track go in ``rows``: its slot and every counter of its pairs back to the
        initial state."""
        slots = v["slots"]
        slots[rows, slot] = 0
        slots[rows, slot, COLUMN["cls"]] = UNKNOWN
        pairs = self._pair_of[slot]
        pairs = pairs[pairs >= 0]
        for name in PAIR_FIELDS:
            v[name][rows, ..., pairs] = UNKNOWN if name in RELATION_STATES else 0

    def _free_slot(self, v: dict[str, np.ndarray], taken: np.ndarray, where: str) -> int:
        """The lowest slot no row holds; else one only a segment row holds (its chains let
        the track go), which it lets go too; when every slot is used, the one whose track
        has been gone longest (its history let go); a keyframe holding more tracks than
        slots is refused."""
        slots = v["slots"]
        col = COLUMN
        used = slots[..., col["used"]] > 0
        unused = (~used.any(axis=0) & ~taken).nonzero()[0]
        if len(unused):
            return int(unused[0])
        let_go = (~used[0] & ~taken).nonzero()[0]
        if not len(let_go):
            candidates = (~taken).nonzero()[0]
            if not len(candidates):
                k = self.spec.max_tracks
                raise FeaturizationError(
                    where, f"more than {k} tracks in one keyframe (max_tracks)"
                )
            let_go = candidates[np.argsort(slots[0, candidates, col["last_seen"]], kind="stable")]
        self._release(v, int(let_go[0]))
        return int(let_go[0])
