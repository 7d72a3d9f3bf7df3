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
from training.evaluate import gnet_demo_answers
from training.perturb import add_spurious_object, repeat_every_keyframe
from training.recipe import recipe_for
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
    data = {k: make_step_sequences(v, spec, classes, recipe.horizon) for k, v in splits.items()}
    trained = train_temporal(
        recipe, spec, classes, data["training"], data["validation"], seed, progress=False
    )

    def answer(demos: list[LabelledSequence]) -> list[DemoAnswers]:
        steps = make_step_sequences(demos, spec, classes, recipe.horizon)
        return [
            sequence_answers(d.name, _label(d, classes), {h: p[h].argmax(axis=1) for h in HEADS})
            for d, p in zip(demos, predict_steps(trained.model, steps), strict=True)
        ]

    return _with_robustness(answer, splits["test"], spec, seed)


def single_graphs(splits: Splits) -> bool:
    """Every sequence one keyframe (MSRC-9's graphs): nothing to window, nothing to predict."""
    return all(len(d.sequence.keyframes) == 1 for split in splits.values() for d in split)


def _graph_spec(vocabulary: Vocabulary, graphs: bool) -> InputSpec:
    # One graph at a time, as MSRC-9's own spec (training.data.msrc9.msrc9_spec) reads it.
    return (
        vocabulary.input_spec(window=1, temporal_edges=False) if graphs else vocabulary.input_spec()
    )


def _both_heads(answers: list[DemoAnswers]) -> list[DemoAnswers]:
    """A one-head model's recognition answers reported for the prediction head too."""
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


def run_gnet(
    splits: Splits, seed: int, options: dict[str, Any], vocabulary: Vocabulary | None = None
) -> Answers:
    vocabulary = vocabulary or maniac_vocabulary()
    classes = list(vocabulary.actions)
    graphs = single_graphs(splits)
    # Single graphs train with MSRC-9's recipe and one head, as gnet reproduce trains them.
    recipe = recipe_for("msrc9" if graphs else "maniac").with_overrides(**options)
    spec = vocabulary.input_spec(
        window=1 if graphs else 4,
        temporal_edges=recipe.temporal_edges,
        position_features=recipe.position_features,
        relation_changes=recipe.relation_changes,
    )
    windows = {k: make_windows(splits[k], spec, classes, recipe.horizon) for k in splits}
    trained = train(
        recipe,
        spec,
        classes,
        windows["training"],
        windows["validation"],
        seed,
        heads=1 if graphs else 2,
        progress=False,
    )

    def answer(demos: list[LabelledSequence]) -> list[DemoAnswers]:
        return _both_heads(gnet_demo_answers(trained.model, demos, spec, classes))

    return _with_robustness(answer, splits["test"], spec, seed)


def run_wl(
    splits: Splits, seed: int, options: dict[str, Any], vocabulary: Vocabulary | None = None
) -> Answers:
    vocabulary = vocabulary or maniac_vocabulary()
    classes = list(vocabulary.actions)
    spec = _graph_spec(vocabulary, single_graphs(splits))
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
