"""The model families every command chooses from, in one table.

Each family is one module here with one class of the shape of
:class:`~training.families.protocol.Family` (its recipe as its parameters, ``fit``
returning the fitted model, ``answers``, ``exports``, ``describe``). The table maps a
``--models`` name to that class and the options a variant fixes (``chain-roles``: the
chain model without object classes). Adding a family is its module and one line here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from training.data.dataset import Vocabulary
from training.families.chain import ChainFamily
from training.families.gnet import GNetFamily
from training.families.protocol import Family
from training.families.sec import SECFamily
from training.families.segments import SEGMENT_OPTIONS
from training.families.stream import STREAM_OPTIONS
from training.families.temporal import TemporalFamily
from training.families.wl import WLFamily


@dataclass(frozen=True)
class Entry:
    family: Any  # a class of the Family shape, with a ``build`` class method
    options: dict[str, Any] = field(default_factory=dict)
    """Fixed options of a variant, under the command line's own."""

    @property
    def prediction_head(self) -> bool:
        return bool(self.family.prediction_head)

    @property
    def demo_rule(self) -> str:
        return str(self.family.demo_rule)

    @property
    def step(self) -> str:
        return str(self.family.step)

    def build(
        self, vocabulary: Vocabulary, options: dict[str, Any], graphs: bool = False
    ) -> Family:
        """The family over ``vocabulary`` with ``options`` on its recipe; ``graphs``: every
        sequence is a single graph (MSRC-9)."""
        built: Family = self.family.build(vocabulary, {**self.options, **options}, graphs)
        return built


FAMILIES: dict[str, Entry] = {
    "chain": Entry(ChainFamily),
    "chain-roles": Entry(ChainFamily, {"object_classes": False}),
    "stream": Entry(ChainFamily, STREAM_OPTIONS),
    "segments": Entry(ChainFamily, SEGMENT_OPTIONS),
    "temporal": Entry(TemporalFamily),
    "gnet": Entry(GNetFamily),
    "wl": Entry(WLFamily),
    "sec": Entry(SECFamily),
}
MODELS = tuple(FAMILIES)
