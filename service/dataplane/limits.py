"""The cost limits of one request, checked before any featurization or model call.

What a request costs grows with what it carries: pydantic objects for every
node and edge (~0.5 KB each), featurization and validation linear in nodes +
edges. So each request is held to keyframes (``GNET_MAX_KEYFRAMES``), nodes
and edges per keyframe (``GNET_MAX_NODES``, ``GNET_MAX_EDGES``), edges of the
whole request (``GNET_MAX_REQUEST_EDGES``) and a work budget
(``GNET_MAX_REQUEST_WORK``; v2: N + E of its tensors): nodes + edges of every
keyframe it carries, plus each keyframe's own cost in its model's family —
one unit for a windowed or temporal model, :data:`CHAIN_KEYFRAME_WORK` for a
chain model, whose step costs the same with 0 or 32 nodes (a batch of 16,384
nearly empty chain keyframes took 3 s on a quarter of the old budget).
Every refusal is a :class:`~service.failures.LimitExceeded` whose
message names the setting and whose field points at what is too big.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from scene_graph import Keyframe
from service.failures import LimitExceeded
from service.predictors.base import CHAIN_KEYFRAME_WORK, KEYFRAME_WORK
from service.settings import Settings

# Each predictor declares its own cost per keyframe (``keyframe_work``); these are theirs.
__all__ = ["CHAIN_KEYFRAME_WORK", "KEYFRAME_WORK", "RequestLimits"]


@dataclass(frozen=True)
class RequestLimits:
    max_keyframes: int
    max_nodes: int
    max_edges: int
    max_request_edges: int
    max_request_work: int
    max_batch: int

    @classmethod
    def of(cls, settings: Settings) -> RequestLimits:
        return cls(
            settings.max_keyframes,
            settings.max_nodes,
            settings.max_edges,
            settings.max_request_edges,
            settings.max_request_work,
            settings.max_batch,
        )

    def keyframe(self, keyframe: Keyframe, field: str) -> None:
        """One keyframe's nodes and edges."""
        if len(keyframe.nodes) > self.max_nodes:
            raise _exceeded(
                len(keyframe.nodes), "nodes", "GNET_MAX_NODES", self.max_nodes, f"{field}.nodes"
            )
        if len(keyframe.edges) > self.max_edges:
            raise _exceeded(
                len(keyframe.edges), "edges", "GNET_MAX_EDGES", self.max_edges, f"{field}.edges"
            )

    def keyframes(
        self, keyframes: Sequence[Keyframe], prefix: str = "", per_keyframe: int = KEYFRAME_WORK
    ) -> None:
        """One sequence's keyframes (a ``/predict`` body, a step's new keyframes), each
        costing ``per_keyframe`` work units beside its nodes and edges."""
        if len(keyframes) > self.max_keyframes:
            raise _exceeded(
                len(keyframes),
                "keyframes",
                "GNET_MAX_KEYFRAMES",
                self.max_keyframes,
                f"{prefix}keyframes",
            )
        for k, keyframe in enumerate(keyframes):
            self.keyframe(keyframe, f"{prefix}keyframes[{k}]")
        self.request(keyframes, f"{prefix}keyframes", per_keyframe)

    def batch(
        self, instances: Sequence[Sequence[Keyframe]], per_keyframe: int = KEYFRAME_WORK
    ) -> None:
        """A ``/predict/batch`` body: each instance as a sequence, and all of them together."""
        if len(instances) > self.max_batch:
            raise _exceeded(
                len(instances), "instances", "GNET_MAX_BATCH", self.max_batch, "instances"
            )
        for i, keyframes in enumerate(instances):
            self.keyframes(keyframes, f"instances[{i}].", per_keyframe)
        self.request([k for keyframes in instances for k in keyframes], "instances", per_keyframe)

    def counted(
        self, sequences: Sequence[tuple[int, int, int]], per_keyframe: int, batch: bool
    ) -> None:
        """The limits that a body's counts alone can break — keyframes, nodes and edges of
        each sequence, (keyframes, nodes, edges) each, and of a batch's instances
        together — in the order the parsed body is checked, before it is parsed; each
        keyframe's own nodes and edges are checked on the parsed body."""
        if not batch:
            (keyframes, nodes, edges), *_ = sequences
            self._counted_sequence(keyframes, nodes, edges, "", per_keyframe)
            return
        if len(sequences) > self.max_batch:
            raise _exceeded(
                len(sequences), "instances", "GNET_MAX_BATCH", self.max_batch, "instances"
            )
        for i, (keyframes, nodes, edges) in enumerate(sequences):
            self._counted_sequence(keyframes, nodes, edges, f"instances[{i}].", per_keyframe)
        keyframes, nodes, edges = (sum(column) for column in zip(*sequences, strict=True))
        self.totals(nodes, edges, "instances", keyframes * per_keyframe)

    def _counted_sequence(
        self, keyframes: int, nodes: int, edges: int, prefix: str, per_keyframe: int
    ) -> None:
        if keyframes > self.max_keyframes:
            raise _exceeded(
                keyframes, "keyframes", "GNET_MAX_KEYFRAMES", self.max_keyframes,
                f"{prefix}keyframes",
            )  # fmt: skip
        self.totals(nodes, edges, f"{prefix}keyframes", keyframes * per_keyframe)

    def request(
        self, keyframes: Iterable[Keyframe], field: str, per_keyframe: int = KEYFRAME_WORK
    ) -> None:
        """The edges and the work of everything one request carries."""
        nodes = edges = count = 0
        for keyframe in keyframes:
            nodes += len(keyframe.nodes)
            edges += len(keyframe.edges)
            count += 1
        self.totals(nodes, edges, field, count * per_keyframe)

    def totals(self, nodes: int, edges: int, field: str, keyframes_work: int = 0) -> None:
        if edges > self.max_request_edges:
            raise _exceeded(
                edges,
                "edges in one request",
                "GNET_MAX_REQUEST_EDGES",
                self.max_request_edges,
                field,
            )
        if nodes + edges + keyframes_work > self.max_request_work:
            raise _exceeded(
                nodes + edges + keyframes_work,
                "work units in one request (nodes + edges + each keyframe's own cost)",
                "GNET_MAX_REQUEST_WORK",
                self.max_request_work,
                field,
            )


def _exceeded(count: int, what: str, setting: str, limit: int, field: str) -> LimitExceeded:
    return LimitExceeded(f"{count} {what} exceed the limit {setting} = {limit}", field=field)
