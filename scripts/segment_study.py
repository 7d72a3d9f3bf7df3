"""Issue 36, session 11: the served segments family, fitted per fold, on validation.

Research code. Uses ``scripts/segment_design.py``'s folds and scoring: each fold's
family is fitted by ``training.families.chain.fit`` (the code ``gnet cv`` and ``gnet
train`` run) on the fold's training demos only, with ``SEGMENT_OPTIONS`` and the
``--variant`` overrides (JSON); it answers the fold's validation demos, the same demos
with one spurious object, and the 16 carried and 16 cut streams chained from them.
Test demos are never read. The per-keyframe answers of both recognition forests (the
segment chain's and the fading chains') are kept under ``--cache``, so decoders over
them (``--weights`` of the product, ``--costs`` of the sticky decoder, 0: argmax) are
scored without refitting. ``"oracle": true`` in ``--variant`` (the study's, not a recipe
field) restarts the segment chain of the validation streams at every true boundary too: a
bound on what a boundary detector could give the served forests.

    GNET_DATA_DIR=/work/shared/datasets OMP_NUM_THREADS=1 .venv/bin/python \\
        scripts/segment_study.py --name base --seeds 0,1,2 --weights 0.25 --costs 0.4 --keeps 0
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import segment_design as sd

from scene_graph.segments import SegmentDecoder, SegmentDecoding
from training.data.dataset import maniac_vocabulary
from training.families.chain import chain_spec_for, fit
from training.families.chain_model import ChainRecipe, product
from training.families.segments import SEGMENT_OPTIONS
from training.perturb import add_spurious_object

CACHE = Path("/tmp/s11/study")


class Oracle:
    """A turnover rule that also holds wherever ``at`` is set (the study's true boundaries)."""

    def __init__(self, rule: Any) -> None:
        self.rule, self.at = rule, False

    def counts_hold(self, new: int, gone: int, hand_seen: bool = True) -> bool:
        return self.at or self.rule.counts_hold(new, gone, hand_seen)

    @property
    def reads_hands(self) -> bool:
        return bool(self.rule.reads_hands)


def states_of(featurizer: Any, seq: Any, oracle: bool) -> np.ndarray:
    """The featurizer's states over ``seq``; with ``oracle``, the segment chain also restarts
    at every true boundary (a bound on what a boundary detector could give)."""
    if not oracle:
        return np.asarray(featurizer.sequence_states(seq.sequence.keyframes))
    rule, labels = Oracle(featurizer.rule), list(seq.labels)
    state, states = featurizer.initial_state(), []
    chain = featurizer.stream
    for t, keyframe in enumerate(seq.sequence.keyframes):
        rule.at = t > 0 and labels[t] != labels[t - 1]
        rows = state.reshape(chain.chains + 1, chain.own_size)
        state = chain._step_chains(rows, keyframe, rule).reshape(-1)
        states.append(state)
    return np.stack(states)


def answers_of(trained: Any, seqs: list[Any], oracle: bool = False) -> list[dict[str, np.ndarray]]:
    featurizer = trained.featurizer
    forests = trained.forests
    split = forests.stream_features
    out = []
    for seq in seqs:
        states = states_of(featurizer, seq, oracle)
        x = featurizer.features_many(states)
        out.append(
            {
                "segment": forests._proba(forests.segment, x[:, split:]),
                "stream": forests._proba(forests.forests["recognition"], x[:, :split]),
                "fresh": featurizer.fresh(states),
                "restarts": featurizer.restarted(states),
            }
        )
    return out


def fold_answers(
    name: str,
    variant: dict[str, Any],
    fold: int,
    seed: int,
    inner: int | None = None,
    parts: int = sd.INNER_FOLDS,
) -> Path:
    part = "" if inner is None else f"i{inner}" + ("" if parts == sd.INNER_FOLDS else f"of{parts}")
    path = CACHE / f"{name}-f{fold}{part}s{seed}.pkl"
    if path.exists():
        return path
    fd = sd.load_fold(fold, seed, inner, parts)
    oracle = bool(variant.get("oracle", False))  # not a recipe field: the study's own
    recipe = ChainRecipe(
        **{**SEGMENT_OPTIONS, **{k: x for k, x in variant.items() if k != "oracle"}}
    )
    spec = chain_spec_for(maniac_vocabulary(), recipe)
    trained = fit(recipe, spec, fd.classes, fd.training, seed)
    extra = [] if inner is None else [100 * parts // sd.INNER_FOLDS + inner]
    rng = np.random.default_rng([91, fold, seed, *extra])
    spurious = [
        add_spurious_object(d, rng, spec.object_labels, spec.relations[0]) for d in fd.single
    ]
    kept = {
        "single": answers_of(trained, fd.single),
        "spurious": answers_of(trained, spurious),
        **{b: answers_of(trained, fd.streams[b], oracle) for b in fd.streams},
    }
    if trained.spec.segments is not None and trained.spec.segments.young_keyframes:
        young = trained.spec.segments.model_dump(
            include={"young_keyframes", "young_reliability", "reliability_floor"}
        )
        for runs in kept.values():
            for r in runs:
                r["young"] = young
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps(kept))
    return path


def decoded(
    run: dict[str, np.ndarray],
    weight: float,
    cost: float,
    stay: float = 0.0,
    keep: float = 1.0,
    settle: float = 0,
    settle_cost: float = 0.0,
    floor: float = 0.0,
) -> np.ndarray:
    """The sticky decoder (``stay`` 0, ``keep`` 1), or a variant: the previous action's head
    start of ``stay`` nats where the segment chain restarts, and scores that keep ``keep``
    of themselves each keyframe (1: a segment's whole evidence; below: the recent); ``keep``
    0: the margin rule, whose segments settle for ``settle`` keyframes at ``settle_cost``, and
    where the fit estimated young reliabilities, hold back actions below ``floor`` (0: none)."""
    p = product(run["segment"], run["stream"], weight)
    if cost == 0:
        return p.argmax(axis=1)
    if keep == 0:  # the margin rule: this keyframe's lead alone (scene_graph/segments.py)
        rule = SegmentDecoding(
            switch_cost=cost,
            rule="margin",
            settle_keyframes=int(settle),
            settle_cost=settle_cost if settle else None,
            **({**run["young"], "reliability_floor": floor} if floor and "young" in run else {}),
        )
        return SegmentDecoder(rule, p.shape[1]).decode(p, run["fresh"], run["restarts"])[:, 0]
    if stay == 0 and keep == 1:
        decoder = SegmentDecoder(SegmentDecoding(switch_cost=cost), p.shape[1])
        return decoder.decode(p, run["fresh"], run["restarts"])[:, 0]
    log_p = np.log(0.02 + 0.98 * p)
    out = np.zeros(len(p), dtype=np.int64)
    scores = log_p[0].copy()
    for t in range(len(p)):
        if t > 0 and run["fresh"][t]:
            if run["restarts"][t]:
                previous = out[t - 1]
                scores = log_p[t].copy()
                scores[previous] += stay
            else:
                best = keep * scores.max()
                scores = log_p[t] + np.maximum(keep * scores, best - cost)
        scores -= scores.max()
        out[t] = int(np.argmax(scores))
    return out


def score(kept: dict[str, Any], fd: sd.FoldData, *how: float) -> dict[str, Any]:
    answers = {b: [decoded(r, *how) for r in kept[b]] for b in fd.streams}
    out = sd.figures(answers, [decoded(r, *how) for r in kept["single"]], fd)
    index = {c: i for i, c in enumerate(fd.classes)}
    right = [
        decoded(r, *how)[-1] == index[d.label]
        for r, d in zip(kept["spurious"], fd.single, strict=True)
    ]
    out["single"]["spurious"] = float(np.mean(right))
    return out


ROWS = [
    ("carried", "keyframe"),
    ("carried", "edit"),
    ("carried", "f1@25"),
    ("carried", "segment_end"),
    ("carried", "delay"),
    ("cut", "keyframe"),
    ("cut", "edit"),
    ("single", "demo"),
    ("single", "window_balanced"),
    ("single", "spurious"),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--name", required=True)
    parser.add_argument("--variant", default="{}", help="ChainRecipe overrides, JSON")
    parser.add_argument("--folds", default="0,1,2,3,4")
    parser.add_argument("--seeds", default="0", help="each a fit per fold; cells: mean ± std")
    parser.add_argument("--weights", default="0.5")
    parser.add_argument("--costs", default="2.5")
    parser.add_argument("--stays", default="0")
    parser.add_argument("--keeps", default="1", help="0: the margin rule")
    parser.add_argument("--settles", default="0:0", help="margin rule: keyframes:cost, ...")
    parser.add_argument("--floors", default="0", help="margin rule: reliability floors, ...")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument(
        "--inner",
        action="store_true",
        help=f"score on every fold's {sd.INNER_FOLDS} inner folds of its non-test demos",
    )
    parser.add_argument(
        "--inner-parts",
        type=int,
        default=sd.INNER_FOLDS,
        help="with --inner: how many parts (3: fits of 64 demos, 6: of 80)",
    )
    parser.add_argument(
        "--per-seed", action="store_true", help="also each seed's row (for paired comparisons)"
    )
    args = parser.parse_args()
    variant = json.loads(args.variant)
    parts = args.inner_parts
    inners: list[int | None] = list(range(parts)) if args.inner else [None]
    cells_of = [
        (f, int(s), i)
        for s in args.seeds.split(",")
        for f in map(int, args.folds.split(","))
        for i in inners
    ]
    with ProcessPoolExecutor(args.jobs) as pool:
        n = len(cells_of)
        folds, seeds_of, inner_of = zip(*cells_of, strict=True)
        paths = list(
            pool.map(
                fold_answers, [args.name] * n, [variant] * n, folds, seeds_of, inner_of, [parts] * n
            )
        )
    units = [(f, s) for f, s, _ in cells_of]
    fds = [sd.load_fold(f, s, i, parts) for f, s, i in cells_of]
    kept = [pickle.loads(p.read_bytes()) for p in paths]
    print(f"{args.name} {variant}, seeds {args.seeds}: the mean of the folds, then ± over seeds")
    heads = " | ".join(f"{b[:5]} {k}" for b, k in ROWS)
    print(f"| w | C | stay | keep | settle | C' | floor | {heads} |")
    grid = [
        (float(w), float(c), float(s), float(k), *map(float, settle.split(":")), floor)
        for w in args.weights.split(",")
        for c in args.costs.split(",")
        for s in args.stays.split(",")
        for k in args.keeps.split(",")
        for settle in args.settles.split(",")
        for floor in map(float, args.floors.split(","))
    ]
    seeds = sorted({s for _, s in units})
    for how in grid:
        figs = [score(k, fd, *how) for k, fd in zip(kept, fds, strict=True)]
        # [seed, row]: each seed's mean over its folds, once for the cells and the seed rows
        per_seed = np.array(
            [
                [
                    (1 if key == "delay" else 100)
                    * np.mean([f[b][key] for f, u in zip(figs, units, strict=True) if u[1] == s])
                    for b, key in ROWS
                ]
                for s in seeds
            ]
        )
        cells = [
            f"{np.mean(column):.1f}" + (f"±{np.std(column, ddof=1):.1f}" if len(seeds) > 1 else "")
            for column in per_seed.T
        ]
        print("| " + " | ".join(f"{x:g}" for x in how) + " | " + " | ".join(cells) + " |")
        if args.per_seed:
            for s, row in zip(seeds, per_seed, strict=True):
                print(f"|   seed {s} | | | | | | | " + " | ".join(f"{x:.1f}" for x in row) + " |")


if __name__ == "__main__":
    main()
