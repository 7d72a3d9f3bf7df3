"""The model families ``gnet cv`` (and ``gnet train --model``) choose from, in one table.

Each :class:`Family` names its cross-validation runner (fit on a fold's
training demos, answer its test demos, perturbed ones too), whether it has a
prediction head of its own, and the rule that makes its answer for a whole
demo. The runners live beside their models: the graph families and the
baselines in :mod:`training.cv_models`, the event-chain model in
:mod:`training.families.chain`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from training.cv_models import run_gnet, run_sec, run_temporal, run_wl
from training.data.dataset import Vocabulary
from training.data.labelled import LabelledSequence
from training.demo_answers import DemoAnswers
from training.families.chain import run_chain_cv
from training.families.stream import STREAM_OPTIONS

Splits = dict[str, list[LabelledSequence]]
Runner = Callable[[Splits, int, dict[str, Any], Vocabulary | None], dict[str, list[DemoAnswers]]]


@dataclass(frozen=True)
class Family:
    run: Runner
    prediction_head: bool
    demo_rule: str
    step: str
    options: dict[str, Any] = field(default_factory=dict)
    """Fixed options of a variant (``chain-roles``: no object classes)."""

    def run_unit(
        self,
        splits: Splits,
        seed: int,
        options: dict[str, Any],
        vocabulary: Vocabulary | None = None,
    ) -> Any:
        """``vocabulary``: the dataset's (None: MANIAC's, as every unit before folder datasets)."""
        return self.run(splits, seed, {**self.options, **options}, vocabulary)


FAMILIES: dict[str, Family] = {
    "chain": Family(run_chain_cv, True, "last keyframe", "keyframe"),
    "chain-roles": Family(
        run_chain_cv, True, "last keyframe", "keyframe", {"object_classes": False}
    ),
    "stream": Family(run_chain_cv, True, "last keyframe", "keyframe", STREAM_OPTIONS),
    "temporal": Family(run_temporal, True, "last step", "keyframe"),
    "gnet": Family(run_gnet, True, "majority vote of windows", "window"),
    "wl": Family(run_wl, False, "majority vote of windows", "window"),
    "sec": Family(run_sec, False, "last prefix", "keyframe"),
}
MODELS = tuple(FAMILIES)
