"""The models ``gnet cv`` compares, each run on one fold's splits with one seed.

Every runner trains (or fits) on the fold's training demos, chooses what it
chooses on the validation demos, and returns its :class:`DemoAnswers` on the
test demos:

* ``temporal``: :class:`~training.model.temporal.TemporalGNet` (recipe
  :data:`~training.train_temporal.TemporalRecipe`), answer = its last step;
* ``gnet``: the windowed GNet of today's default recipe, answer = majority vote
  of its windows;
* ``wl``: the Weisfeiler-Lehman subtree kernel + SVM over the same windows
  (recognition only; its answer is reported for the prediction head too);
* ``sec``: semantic event chains, 1-nearest neighbour (recognition only, idem).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from scene_graph import InputSpec
from training.baselines.sec import SECClassifier
from training.baselines.wl import wl_svm
from training.data.dataset import Vocabulary, maniac_vocabulary
from training.data.labelled import LabelledSequence
from training.data.maniac import ACTIONS
from training.data.step_windows import make_step_sequences, step_windows
from training.data.windows import make_windows
from training.demo_answers import (
    FRACTIONS,
    HEADS,
    DemoAnswers,
    seen_after,
    sequence_answers,
    windowed_answers,
)
from training.evaluate import gnet_demo_answers, gnet_probabilities
from training.perturb import add_spurious_object, repeat_every_keyframe
from training.recipe import recipe_for
from training.streams.chained import STREAM_SPLITS
from training.train import train
from training.train_temporal import TEMPORAL_DEFAULT, predict_steps, train_temporal

Splits = dict[str, list[LabelledSequence]]
Answers = dict[str, list[DemoAnswers]]  # "clean" (the test demos), and perturbed ones
CLASSES = list(ACTIONS)
# Every runner takes the dataset's vocabulary (MANIAC's when none is given): its object
# labels and relations build the spec, its actions are the classes.


def _label(demo: LabelledSequence, classes: list[str] = CLASSES) -> int:
    return classes.index(demo.label)


def _with_robustness(
    answer: Callable[[list[LabelledSequence]], list[DemoAnswers]],
    demos: list[LabelledSequence],
    spec: InputSpec,
    seed: int,
) -> Answers:
    """The test demos as recorded, with every keyframe sent twice, and with a spurious
    object touching a random real node in every keyframe (section 3 of issue 10)."""
    rng = np.random.default_rng(seed)
    spurious = [add_spurious_object(d, rng, spec.object_labels, spec.relations[0]) for d in demos]
    return {
        "clean": answer(demos),
        "repeated": answer([repeat_every_keyframe(d) for d in demos]),
        "spurious": answer(spurious),
    }


def run_temporal(
    splits: Splits, seed: int, options: dict[str, Any], vocabulary: Vocabulary | None = None
) -> Answers:
    vocabulary = vocabulary or maniac_vocabulary()
    classes = list(vocabulary.actions)
    recipe = TEMPORAL_DEFAULT.with_overrides(**options)
    spec = vocabulary.input_spec(
        position_features=recipe.position_features,
        relation_changes=recipe.relation_changes,
        node_positions=recipe.node_positions,
    )
    data = {
        k: make_step_sequences(v, spec, classes, recipe.horizon)
        for k, v in splits.items()
        if k not in STREAM_SPLITS
    }
    trained = train_temporal(
        recipe, spec, classes, data["training"], data["validation"], seed, progress=False
    )

    def answer(demos: list[LabelledSequence]) -> list[DemoAnswers]:
        steps = make_step_sequences(demos, spec, classes, recipe.horizon)
        return [
            sequence_answers(d.name, _label(d, classes), {h: p[h].argmax(axis=1) for h in HEADS})
            for d, p in zip(demos, predict_steps(trained.model, steps), strict=True)
        ]

    out = _with_robustness(answer, splits["test"], spec, seed)
    return out | {k: answer(v) for k, v in splits.items() if k in STREAM_SPLITS}


def run_gnet(
    splits: Splits, seed: int, options: dict[str, Any], vocabulary: Vocabulary | None = None
) -> Answers:
    vocabulary = vocabulary or maniac_vocabulary()
    classes = list(vocabulary.actions)
    recipe = recipe_for("maniac").with_overrides(**options)
    spec = vocabulary.input_spec(
        temporal_edges=recipe.temporal_edges,
        position_features=recipe.position_features,
        relation_changes=recipe.relation_changes,
    )
    windows = {
        k: make_windows(splits[k], spec, classes, recipe.horizon)
        for k in splits
        if k not in STREAM_SPLITS
    }
    trained = train(
        recipe, spec, classes, windows["training"], windows["validation"], seed, progress=False
    )
    out = _with_robustness(
        lambda demos: gnet_demo_answers(trained.model, demos, spec, classes),
        splits["test"],
        spec,
        seed,
    )

    def every_keyframe(demos: list[LabelledSequence]) -> list[DemoAnswers]:
        """On a stream: the answer on the newest window after every keyframe."""
        return [
            sequence_answers(
                d.name, _label(d, classes), {h: p.argmax(axis=1) for h, p in q.items()}
            )
            for d, q in zip(demos, gnet_probabilities(trained.model, demos, spec), strict=True)
        ]

    return out | {k: every_keyframe(v) for k, v in splits.items() if k in STREAM_SPLITS}


def run_wl(
    splits: Splits, seed: int, options: dict[str, Any], vocabulary: Vocabulary | None = None
) -> Answers:
    vocabulary = vocabulary or maniac_vocabulary()
    classes = list(vocabulary.actions)
    spec = vocabulary.input_spec()
    names = classes
    train_windows = make_windows(splits["training"] + splits["validation"], spec, classes)
    newest = [step_windows(d.sequence.keyframes, spec) for d in splits["test"]]
    result = wl_svm(
        [w.graph for w in train_windows],
        np.array([w.recognition for w in train_windows]),
        [g for graphs in newest for g in graphs],
        seed=seed,
    )
    out, offset = [], 0
    for demo, graphs in zip(splits["test"], newest, strict=True):
        predicted = result.predicted[offset : offset + len(graphs)]
        offset += len(graphs)
        out.append(
            windowed_answers(
                demo.name,
                _label(demo, names),
                {h: predicted for h in HEADS},
                spec.window,
                len(names),
            )
        )
    return {"clean": out}


def run_sec(
    splits: Splits, seed: int, options: dict[str, Any], vocabulary: Vocabulary | None = None
) -> Answers:
    classes = list((vocabulary or maniac_vocabulary()).actions)
    references = splits["training"] + splits["validation"]
    classifier = SECClassifier(
        [d.sequence.keyframes for d in references], [_label(d, classes) for d in references]
    )
    out = []
    for demo in splits["test"]:
        keyframes = demo.sequence.keyframes
        total = len(keyframes)
        # One answer per prefix length that the steps and the fractions need.
        lengths = set(range(1, total + 1)) | {seen_after(float(f), total) for f in FRACTIONS}
        by_length = {n: classifier.predict(keyframes[:n], n / total) for n in sorted(lengths)}
        steps = np.array([by_length[n] for n in range(1, total + 1)])
        out.append(sequence_answers(demo.name, _label(demo, classes), {h: steps for h in HEADS}))
    return {"clean": out}
