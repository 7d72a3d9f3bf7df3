"""Reading the event-chain features off the state: the roles, then every counter summed
over the track pairs of each role pair (the feature list of :mod:`scene_graph.chain`).

:class:`ChainReadout` is the read side of :class:`~scene_graph.chain.ChainFeaturizer`,
which builds the index tables it reads with. It reads many states in one pass (the
prefixes of a whole demo, for ``/predict`` and for training), each row exactly what the
state alone gives: only the slots and pairs some state uses are read, and every sum is
added in the order a single state's would be.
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
from scene_graph.chain_spec import ERRATIC_HOLD, ERRATIC_PARTNERS, ROLES, ChainSpec

MOVED_ROLES = np.array([ROLES.index(name) for name in ("tool", "manipulated", "support")])


def _masked_sum(values: np.ndarray, mask: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Sums along the last axis of the values where ``mask`` holds (``count`` of them), added
    as ``np.sum`` adds the compacted values, so a row reads the same alone or among others:
    one after the other below eight values (a masked-out value adds a zero, which changes
    nothing), ``np.sum``'s own pairwise order from eight on."""
    masked = np.where(mask, values, values.dtype.type(0))
    if masked.shape[-1] == 0:
        return masked.sum(axis=-1)
    out = np.cumsum(masked, axis=-1)[..., -1]
    many = count >= 8
    if many.any():
        values, mask = np.broadcast_arrays(values, mask)
        for where in zip(*np.nonzero(np.broadcast_to(many, out.shape)), strict=True):
            out[where] = values[where][mask[where]].sum()
    return out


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

    def roles(self, state: np.ndarray) -> np.ndarray:
        """Each slot's role (index into ROLES), -1 for an unused slot."""
        return self._roles(self._layout.views_many(state[None]))[0][0]

    def _roles(self, v: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The roles [N, K] of N states' views, and the slots any of the states holds."""
        slots = v["slots"]
        used = slots[..., COLUMN["used"]] > 0
        role = np.full(used.shape, -1, dtype=np.int64)
        live = np.flatnonzero(used.any(axis=0))
        role[:, live] = self._live_roles(v, slots[:, live], live)
        return role, live

    def _live_roles(
        self, v: dict[str, np.ndarray], slots: np.ndarray, live: np.ndarray
    ) -> np.ndarray:
        """The roles [N, L] of the ``live`` slots (their rows of ``slots``)."""
        col = COLUMN
        used = slots[..., col["used"]] > 0
        cls = slots[..., col["cls"]].astype(np.int64)
        role = np.where(used, self._fixed_role[cls], -1)
        role[used & (role < 0)] = ROLES.index("other")
        between = self._pair_of[live][:, live]
        touches = v["in_contact"].sum(axis=1)[:, between]  # [N, L, L]; diagonal: -1
        first = v["first_touch"][:, between].astype(np.float64)
        diagonal = np.arange(len(live))
        touches[:, diagonal, diagonal] = 0
        if self.spec.erratic_onsets is not None:
            onsets = v["onsets"].sum(axis=1)[:, between]
            onsets[:, diagonal, diagonal] = 0
            began, held = onsets.sum(axis=2), touches.sum(axis=2)  # [N, L]
            partners = (onsets > 0).sum(axis=2)
            erratic = (began >= self.spec.erratic_onsets) & (held <= ERRATIC_HOLD * began)
            erratic &= partners >= ERRATIC_PARTNERS
            role[erratic] = -1
        never = np.float64(np.inf)
        rows = np.arange(len(role))
        for name, partner_roles in (
            ("manipulated", ("hand", "tool")),
            ("support", ("manipulated",)),
        ):
            partners = role == ROLES.index(partner_roles[0])
            for partner in partner_roles[1:]:
                partners |= role == ROLES.index(partner)
            mask = partners[:, None, :]
            count = _masked_sum(touches, mask, partners.sum(axis=1)[:, None])
            touched = mask & (touches > 0)
            earliest = np.where(touched, first, never).min(axis=2, initial=never)
            count[role != ROLES.index("other")] = 0
            chosen = count.max(axis=1, initial=0) > 0
            if chosen.any():
                # Most touched first, then earliest touched, then the lowest slot
                # (the order of the nodes in a keyframe never decides: ids and lists are free).
                born, cls_seen = slots[..., col["born"]], slots[..., col["cls"]]
                slot = np.tile(diagonal, len(rows))
                state = np.repeat(rows, len(live))
                keys = (cls_seen, born, earliest, -count)
                order = np.lexsort((slot, *(key.ravel() for key in keys), state))
                best = order.reshape(role.shape)[:, 0] % len(live)
                role[rows[chosen], best[chosen]] = ROLES.index(name)
        return role

    def _features(self, states: np.ndarray) -> np.ndarray:
        """The feature vectors [N, F] of N states [N, own state size], in one pass: every
        sum in the order of one state's, so a row is the same read alone or with others."""
        v = self._layout.views_many(states)
        slots = v["slots"]
        col = COLUMN
        role, live = self._roles(v)
        i, j = self._pairs
        valid = (role[:, i] >= 0) & (role[:, j] >= 0) & (v["met"] > 0)  # [N, P]
        read = np.flatnonzero(valid.any(axis=0))  # the pairs any state reads
        valid = valid[:, read]
        pi, pj = i[read], j[read]
        ri, rj = role[:, pi], role[:, pj]
        swap = (ri > rj)[:, None, :]
        same = (ri == rj)[:, None, :]
        n = len(self._role_pairs)
        rp = self._role_pair_index[ri, rj]
        onehot = ((rp[..., None] == np.arange(n)) & valid[..., None]).astype(np.float64)
        alive = slots[..., col["alive"]] > 0
        both_alive = (alive[:, pi] & alive[:, pj])[:, None, :]
        rows = [v[name][..., read] for name in COUNTERS]
        rows.append((v["contact"][..., read] > 0) & both_alive)
        # The vertical relation is oriented (i above j): mirror it where the pair's roles come
        # in the other order, and count both orientations for a pair of one role.
        vm = v["vertical_moves"][..., read]
        mirrored = vm[:, MIRROR]
        rows.append(np.where(swap, mirrored, vm) + np.where(same, mirrored, 0))
        vertical = v["vertical"][:, None, read]
        flipped = np.where(vertical >= 0, 2 - vertical, vertical)
        oriented_now = np.where(swap, flipped, vertical)
        states_of = np.arange(len(VERTICAL))[:, None]
        rows.append(
            (oriented_now == states_of).astype(np.float64) + (same & (flipped == states_of))
        )
        for name, labels in (("distance", DISTANCE), ("motion", MOTION)):
            rows.append(v[f"{name}_moves"][..., read])
            rows.append(v[name][:, None, read] == np.arange(len(labels))[:, None])
        per_pair = np.concatenate([np.asarray(r, dtype=np.float64) for r in rows], axis=1)
        # Sums of float32 counters in float64 are exact, so the product's order does not matter.
        out: list[np.ndarray] = [np.matmul(per_pair, onehot).reshape(len(states), -1)]
        used = role >= 0
        owner = np.flatnonzero(used.ravel())
        bins = (np.arange(len(states))[:, None] * 5 + role).ravel()[owner]
        for name in ("used", "alive", "births", "deaths", "late"):
            weights = slots[..., col[name]].ravel()[owner]
            per_role = np.bincount(bins, weights=weights, minlength=len(states) * 5)
            out.append(per_role.reshape(len(states), 5))
        gone = (slots[..., col["used"]] - slots[..., col["alive"]]).ravel()[owner]
        out.append(np.bincount(bins, weights=gone, minlength=len(states) * 5).reshape(-1, 5))
        out.append(self._moved(v["header"], slots[:, live], role[:, live]))
        if self.spec.object_classes:
            c = len(self.spec.object_labels)
            cls = slots[..., col["cls"]].astype(np.int64)
            by_class = (np.arange(len(states))[:, None] * 5 * c + role * c + cls).ravel()[owner]
            out.append(np.bincount(by_class, minlength=len(states) * 5 * c).reshape(-1, 5 * c))
            pairs = len(self._class_pairs)
            cp = self._class_pair_index[cls[:, pi], cls[:, pj]]
            cp = (np.arange(len(states))[:, None] * pairs + cp)[valid]
            for name in ("onsets", "offsets"):
                counts = v[name][..., read].sum(axis=1)[valid]
                per_pair_class = np.bincount(cp, weights=counts, minlength=len(states) * pairs)
                out.append(per_pair_class.reshape(-1, pairs))
        return np.concatenate(out, axis=1).astype(np.float32)

    def _moved(self, header: np.ndarray, slots: np.ndarray, role: np.ndarray) -> np.ndarray:
        """Where the objects of a role went, in units of the sequence's scale: per role (tool,
        manipulated, support), [placed, mean dx, mean dy, mean path] over its tracks (tools:
        several), [N, 12]."""
        col = COLUMN
        has_scale = header[:, HEADER.index("has_scale")] > 0
        scale = np.where(has_scale, header[:, HEADER.index("scale")], np.float32(1))[:, None]
        placed = slots[..., col["placed"]] > 0
        moves = np.stack(
            [
                (slots[..., col["x"]] - slots[..., col["x0"]]) / scale,
                (slots[..., col["y"]] - slots[..., col["y0"]]) / scale,
                slots[..., col["path"]] / scale,
            ],
            axis=1,
        )  # [N, 3, K]
        members = (role[:, None, :] == MOVED_ROLES[:, None]) & placed[:, None, :]  # [N, 3, K]
        count = members.sum(axis=2)
        sums = _masked_sum(moves[:, None], members[:, :, None], count[..., None])
        means = sums / np.maximum(count, 1).astype(np.float32)[..., None]  # [N, roles, 3]
        shown = (has_scale[:, None] & (count > 0))[..., None]
        moved = np.concatenate([np.ones_like(means[..., :1], dtype=np.float64), means], axis=2)
        return np.where(shown, moved, 0.0).reshape(len(role), -1)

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
