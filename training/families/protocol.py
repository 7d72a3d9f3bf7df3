"""The one shape of a model family, and what every command does with any family.

A family is a frozen object in scikit-learn's shape: its parameters are the
vocabulary it reads and its recipe, fixed at construction (nothing is fitted
there); :meth:`Family.fit` returns the fitted model, which the other methods
take. ``gnet cv`` drives any family through :func:`unit_answers`: fit on a
fold's splits, answer its test demos as recorded and under the perturbations
the family reports (:data:`~training.demo_answers.PERTURBATIONS`), one
robustness set for all.

A new family is one module under ``training/families/`` with a class of this
shape and one entry in the table of :mod:`training.families`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Protocol

import numpy as np

from training.data.dataset import Vocabulary
from training.data.labelled import LabelledSequence
from training.demo_answers import HEADS, DemoAnswers
from training.perturb import (
    add_spurious_object,
    flicker_contacts,
    miss_detections,
    repeat_every_keyframe,
    rescaled,
    without_positions,
)

Splits = dict[str, list[LabelledSequence]]
Answers = dict[str, list[DemoAnswers]]
"""``clean`` (the test demos as recorded) and one list per perturbation."""


class Family(Protocol):
    """What ``gnet cv`` (and the table of :mod:`training.families`) needs of a family."""

    name: ClassVar[str]
    reads: ClassVar[str]
    """What it reads off a sequence, in words (``results.md`` and ``describe`` say it)."""
    prediction_head: ClassVar[bool]
    demo_rule: ClassVar[str]
    step: ClassVar[str]
    perturbations: ClassVar[tuple[str, ...]]
    """The perturbed test sets its units answer beside the clean one."""
    vocabulary: Vocabulary

    @property
    def recipe(self) -> Any: ...

    def fit(self, splits: Splits, seed: int) -> Any:
        """The model fitted on ``splits`` (training, and validation to choose on or fit on)."""
        ...

    def answers(self, trained: Any, sequences: Sequence[LabelledSequence]) -> list[DemoAnswers]:
        """Both heads' answers on each sequence (a one-head family repeats its recognition)."""
        ...

    def exports(self, trained: Any, reference: Sequence[LabelledSequence]) -> list[Any] | None:
        """The graphs to publish (``training.publish.Export``), gated on ``reference``; None
        for a family that cannot be served."""
        ...

    def describe(self, trained: Any) -> dict[str, Any]:
        """What it is, for a report: family, what it reads, recipe, spec, classes."""
        ...


def single_graphs(splits: Splits) -> bool:
    """Every sequence one keyframe (MSRC-9's graphs): nothing to window, nothing to predict."""
    return all(len(d.sequence.keyframes) == 1 for split in splits.values() for d in split)


def both_heads(answers: list[DemoAnswers]) -> list[DemoAnswers]:
    """A one-head model's recognition answers, reported for the prediction head too."""
    return [
        DemoAnswers(
            a.name,
            a.label,
            a.num_keyframes,
            {h: a.steps.get(h, a.steps["recognition"]) for h in HEADS},
            {f: {h: v.get(h, v["recognition"]) for h in HEADS} for f, v in a.answers.items()},
        )
        for a in answers
    ]


def unit_answers(family: Family, trained: Any, demos: list[LabelledSequence], seed: int) -> Answers:
    """The test demos as recorded and under each perturbation the family reports (section 3
    of issue 10): every keyframe sent twice, a spurious object touching a random real node
    in every keyframe (drawn from ``seed``), no positions, coordinates × 1000 shifted by 7,
    contacts that flicker (each touching edge dropped with probability 0.1 in each keyframe)
    and missed detections (each node dropped with probability 0.05 in each keyframe)."""
    vocabulary = family.vocabulary
    rng = np.random.default_rng(seed)
    perturbed: dict[str, Callable[[], list[LabelledSequence]]] = {
        "repeated": lambda: [repeat_every_keyframe(d) for d in demos],
        "spurious": lambda: [
            add_spurious_object(d, rng, list(vocabulary.object_labels), vocabulary.relations[0])
            for d in demos
        ],
        "no_positions": lambda: [without_positions(d) for d in demos],
        "rescaled": lambda: [rescaled(d, 1000.0, 7.0) for d in demos],
        "flicker": lambda: [flicker_contacts(d, rng, vocabulary.relations[0]) for d in demos],
        "missed": lambda: [miss_detections(d, rng) for d in demos],
    }
    out = {"clean": family.answers(trained, demos)}
    for condition in family.perturbations:
        out[condition] = family.answers(trained, perturbed[condition]())
    return out


def keyframe_answers(
    family: Family, trained: Any, sequences: Sequence[LabelledSequence]
) -> list[DemoAnswers] | None:
    """Each head's answer after every keyframe (what a stream is scored on): a family's own
    ``keyframe_answers`` where it has one (a windowed family, on its newest window), its
    answers where it steps by keyframe, else None."""
    own = getattr(family, "keyframe_answers", None)
    if own is not None:
        answered: list[DemoAnswers] = own(trained, sequences)
        return answered
    return family.answers(trained, sequences) if family.step == "keyframe" else None
