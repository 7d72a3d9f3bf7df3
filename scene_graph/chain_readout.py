"""Reading the event-chain features off the state: the roles, then every counter summed
over the track pairs of each role pair (the feature list of :mod:`scene_graph.chain`).

:class:`ChainReadout` is the read side of :class:`~scene_graph.chain.ChainFeaturizer`,
which builds the index tables it reads with.
"""

from __future__ import annotations

import numpy as np

from scene_graph.chain_layout import (
    COLUMN,
    COUNTERS,
    DISTANCE,
    HEADER,
    MIRROR,
    MOTION,
    VERTICAL,
    Layout,
    transitions,
)
from scene_graph.chain_spec import ROLES, ChainSpec


class ChainReadout:
    """Roles and features of a state; the tables are the featurizer's."""

    spec: ChainSpec
    _layout: Layout
    _pairs: tuple[np.ndarray, np.ndarray]
    _pair_of: np.ndarray
    _fixed_role: np.ndarray
    _role_pairs: list[tuple[int, int]]
    _role_pair_index: np.ndarray
    _class_pairs: list[tuple[int, int]]
    _class_pair_index: np.ndarray

    def check_state(self, state: np.ndarray, where: str = "state") -> None:
        raise NotImplementedError

    def roles(self, state: np.ndarray) -> np.ndarray:
        """Each slot's role (index into ROLES), -1 for an unused slot."""
        return self._roles(self._layout.views(state))

    def _roles(self, v: dict[str, np.ndarray]) -> np.ndarray:
        slots = v["slots"]
        col = COLUMN
        used = slots[:, col["used"]] > 0
        cls = slots[:, col["cls"]].astype(np.int64)
        role = np.where(used, self._fixed_role[cls], -1)
        role[used & (role < 0)] = ROLES.index("other")
        touches = v["in_contact"].sum(axis=0)[self._pair_of]  # [K, K]; the diagonal reads -1
        first = v["first_touch"][self._pair_of].astype(np.float64)
        np.fill_diagonal(touches, 0)
        never = np.float64(np.inf)
        for name, partner_roles in (
            ("manipulated", ("hand", "tool")),
            ("support", ("manipulated",)),
        ):
            partners = np.zeros(len(role), dtype=bool)
            for partner in partner_roles:
                partners |= role == ROLES.index(partner)
            count = touches[:, partners].sum(axis=1)
            touched = touches[:, partners] > 0
            earliest = np.where(touched, first[:, partners], never).min(axis=1, initial=never)
            count[role != ROLES.index("other")] = 0
            if count.max(initial=0) > 0:
                # Most touched first, then earliest touched, then the lowest slot.
                # (the order of the nodes in a keyframe never decides: ids and lists are free)
                born, cls = slots[:, col["born"]], slots[:, col["cls"]]
                best = np.lexsort((np.arange(len(count)), cls, born, earliest, -count))[0]
                role[best] = ROLES.index(name)
        return role

    def features(self, state: np.ndarray) -> np.ndarray:
        """The feature vector [F] float32 of the prefix the state has read."""
        self.check_state(state)
        v = self._layout.views(state)
        slots = v["slots"]
        col = COLUMN
        role = self._roles(v)
        i, j = self._pairs
        valid = (role[i] >= 0) & (role[j] >= 0) & (v["met"] > 0)
        pi, pj = i[valid], j[valid]
        rp = self._role_pair_index[role[pi], role[pj]]
        swap = role[pi] > role[pj]
        same = role[pi] == role[pj]
        n = len(self._role_pairs)
        onehot = np.zeros((len(rp), n))
        onehot[np.arange(len(rp)), rp] = 1.0
        alive = slots[:, col["alive"]] > 0
        both_alive = (alive[i] & alive[j])[valid]
        rows = [v[name][:, valid] for name in COUNTERS]
        rows.append((v["contact"][:, valid] > 0) & both_alive)
        # The vertical relation is oriented (i above j): mirror it where the pair's roles come
        # in the other order, and count both orientations for a pair of one role.
        vm = v["vertical_moves"][:, valid]
        rows.append(np.where(swap, vm[MIRROR], vm) + np.where(same, vm[MIRROR], 0))
        vertical = v["vertical"][valid]
        flipped = np.where(vertical >= 0, 2 - vertical, vertical)
        oriented_now = np.where(swap, flipped, vertical)
        states = np.arange(len(VERTICAL))[:, None]
        rows.append((oriented_now == states).astype(np.float64) + (same & (flipped == states)))
        for name, labels in (("distance", DISTANCE), ("motion", MOTION)):
            rows.append(v[f"{name}_moves"][:, valid])
            rows.append(v[name][valid] == np.arange(len(labels))[:, None])
        per_pair = np.concatenate([np.asarray(r, dtype=np.float64) for r in rows])
        out: list[np.ndarray] = [(per_pair @ onehot).ravel()]
        used = role >= 0
        for name in ("used", "alive", "births", "deaths", "late"):
            out.append(np.bincount(role[used], weights=slots[used, col[name]], minlength=5))
        gone = slots[used, col["used"]] - slots[used, col["alive"]]
        out.append(np.bincount(role[used], weights=gone, minlength=5))
        # Where the objects of a role went, in units of the sequence's scale.
        header = v["header"]
        scale = float(header[HEADER.index("scale")]) if header[HEADER.index("has_scale")] else 0
        for name in ("tool", "manipulated", "support"):
            members = np.flatnonzero((role == ROLES.index(name)) & (slots[:, col["placed"]] > 0))
            moved = np.zeros(4)
            if scale > 0 and len(members):  # the mean over the role's tracks (tools: several)
                dx = (slots[members, col["x"]] - slots[members, col["x0"]]) / scale
                dy = (slots[members, col["y"]] - slots[members, col["y0"]]) / scale
                path = slots[members, col["path"]] / scale
                n = len(members)  # (sum / n is np.mean's own arithmetic, without its overhead)
                moved = np.array([1.0, dx.sum() / n, dy.sum() / n, path.sum() / n])
            out.append(moved)
        if self.spec.object_classes:
            c = len(self.spec.object_labels)
            cls = slots[:, col["cls"]].astype(np.int64)
            out.append(np.bincount(role[used] * c + cls[used], minlength=5 * c).astype(float))
            cp = self._class_pair_index[cls[pi], cls[pj]]
            for name in ("onsets", "offsets"):
                counts = v[name][:, valid].sum(axis=0)
                out.append(np.bincount(cp, weights=counts, minlength=len(self._class_pairs)))
        return np.concatenate(out).astype(np.float32)

    def _names(self) -> list[str]:
        pairs = [f"{ROLES[a]}-{ROLES[b]}" for a, b in self._role_pairs]
        names: list[str] = []
        for name in ("onsets", "offsets", "in_contact", "initial", "at_start", "contact_now"):
            names += [f"{name}.{rel}.{p}" for rel in self.spec.relations for p in pairs]
        for a, b in transitions(VERTICAL):
            names += [f"vertical.{VERTICAL[a]}>{VERTICAL[b]}.{p}" for p in pairs]
        names += [f"vertical_now.{s}.{p}" for s in VERTICAL for p in pairs]
        for label, states in (("distance", DISTANCE), ("motion", MOTION)):
            for a, b in transitions(states):
                names += [f"{label}.{states[a]}>{states[b]}.{p}" for p in pairs]
            names += [f"{label}_now.{s}.{p}" for s in states for p in pairs]
        for name in ("tracks", "alive", "births", "deaths", "late", "gone"):
            names += [f"{name}.{role}" for role in ROLES]
        for role in ("tool", "manipulated", "support"):
            names += [f"{role}.{what}" for what in ("placed", "dx", "dy", "path")]
        if self.spec.object_classes:
            labels = self.spec.object_labels
            names += [f"class.{role}.{label}" for role in ROLES for label in labels]
            for name in ("touch_onsets", "touch_offsets"):
                names += [f"{name}.{labels[a]}-{labels[b]}" for a, b in self._class_pairs]
        return names
