"""Issue 36, session 10: a segment chain restarted where the scene's tracks turn over.

Research code (the served model is ``training/families/segments.py``). Uses
``scripts/segment_design.py``'s folds, caches and scoring: fit on each fold's training
demos (and the streams chained from them) only, scored on its validation demos and the
streams chained from those; test demos are never read. Seed 0.

A keyframe turns the scene over when at least one track is new (not seen in the
``--memory`` keyframes before), at least one track seen at the keyframe before is gone,
and at least ``--min-changed`` did either. The segment chain is the plain chain (decay 1)
restarted there. Designs (``--designs``):

* ``B-<trees>-<leaf>``: one forest over [segment chain ‖ its length];
* ``A-<trees>-<leaf>``: one forest over [stream chain ‖ segment chain ‖ length].

Each forest's answer is multiplied with the stream forest's (30 trees of leaf 5, the
served segments model's, from ``decode_study.py``'s cache) to the power ``--weights``
(0: the forest alone), then decoded by the sticky filter (``scene_graph/segments.py``,
``--costs``; 0: argmax) whose scores restart at each turnover, giving the previous action
a head start of ``--stays`` nats (-1: no restart of the decoder).

    GNET_DATA_DIR=/work/shared/datasets OMP_NUM_THREADS=1 .venv/bin/python \\
        scripts/turnover_study.py --designs B-60-3 --weights 0,0.5,1 --stays 0,1
"""

from __future__ import annotations

# ruff: noqa: B023  (the closures handed to cached() run at once, inside their loop iteration)
import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import decode_study as ds
import segment_design as sd

from scene_graph.segments import SegmentDecoder, SegmentDecoding
from training.data.labelled import LabelledSequence


def turnovers(seq: LabelledSequence, min_changed: int, memory: int) -> np.ndarray:
    """The start of the detected segment each keyframe lies in."""
    frames = seq.sequence.keyframes
    out = np.zeros(len(frames), dtype=np.int64)
    recent: list[set[int]] = []
    for t, keyframe in enumerate(frames):
        ids = {n.id for n in keyframe.nodes}
        if t > 0:
            new = len(ids - set().union(*recent[-memory:]))
            gone = len(recent[-1] - ids)
            turned = new >= 1 and gone >= 1 and new + gone >= min_changed
            out[t] = t if turned else out[t - 1]
        recent.append(ids)
    return out


def decode(p: np.ndarray, starts: np.ndarray, cost: float, stay: float) -> np.ndarray:
    if cost == 0:
        return p.argmax(axis=1)
    dec = SegmentDecoder(SegmentDecoding(switch_cost=cost), p.shape[1])
    k = p.shape[1]
    out = np.empty(len(p), dtype=np.int64)
    state = dec.initial_state()
    for t in range(len(p)):
        if t > 0 and starts[t] == t and stay >= 0:
            current = int(state[2 * k + 1])
            state[:k] = -stay
            state[current] = 0
        state = dec.step(state, p[t])
        out[t] = dec.columns(state)[0]
    return out


def product(p: np.ndarray, q: np.ndarray, weight: float) -> np.ndarray:
    log = np.log(0.02 + 0.98 * p) + weight * np.log(0.02 + 0.98 * q)
    odds = np.exp(log - log.max(axis=1, keepdims=True))
    return odds / odds.sum(axis=1, keepdims=True)


def floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--designs", default="B-60-3")
    parser.add_argument("--folds", default="0,1,2,3,4")
    parser.add_argument("--min-changed", type=int, default=3)
    parser.add_argument("--memory", type=int, default=3)
    parser.add_argument("--costs", default="0,1.5,2.5,3.5")
    parser.add_argument("--weights", default="0,0.5")
    parser.add_argument("--stays", default="0")
    parser.add_argument(
        "--stream-own", action="store_true", help="the stream forest without its context chain"
    )
    args = parser.parse_args()
    if args.stream_own:
        ds.OWN = sd.OWN_WIDTH
    results: dict[tuple[str, float, float, float], list[dict[str, Any]]] = {}
    for fold in (int(f) for f in args.folds.split(",")):
        fd = sd.load_fold(fold, 0)
        tag, rule = f"f{fold}s0", f"segdet{args.min_changed}m{args.memory}"

        def segment_rows(name: str, seqs: list[LabelledSequence]) -> list[np.ndarray]:
            return sd.cached(
                f"{tag}-{name}-{rule}",
                lambda: [
                    sd.segment_rows(s, turnovers(s, args.min_changed, args.memory)) for s in seqs
                ],
            )

        val = {**{b: fd.streams[b] for b in sd.BOUNDARIES}, "single": fd.single}
        train_segment = segment_rows("train", fd.train_seqs)
        train_stream = sd.stream_feats(f"{tag}-train", fd.train_seqs)
        val_segment = {b: segment_rows(f"val-{b}", s) for b, s in val.items()}
        val_stream = {b: sd.stream_feats(f"{tag}-val-{b}", s) for b, s in val.items()}
        starts = {
            b: [turnovers(s, args.min_changed, args.memory) for s in seqs]
            for b, seqs in val.items()
        }
        stream_p = ds.probabilities(fd, 30, 5)
        for design in args.designs.split(","):
            kind, trees, leaf = design.split("-")

            def rows(stream: np.ndarray, segment: np.ndarray, kind: str = kind) -> np.ndarray:
                return segment if kind == "B" else np.concatenate([stream, segment], axis=1)

            train = [rows(s, x) for s, x in zip(train_stream, train_segment, strict=True)]
            forest, _ = sd.fit(train, fd.train_seqs, fd.classes, int(trees), int(leaf), 0)
            mine = {
                b: [
                    sd.proba(forest, rows(s, x))
                    for s, x in zip(val_stream[b], val_segment[b], strict=True)
                ]
                for b in val
            }
            for weight in floats(args.weights):
                p = {
                    b: [product(a, q, weight) for a, q in zip(mine[b], stream_p[b], strict=True)]
                    for b in val
                }
                for cost in floats(args.costs):
                    for stay in floats(args.stays):
                        answers = {
                            b: [
                                decode(x, s, cost, stay)
                                for x, s in zip(p[b], starts[b], strict=True)
                            ]
                            for b in val
                        }
                        figures = sd.figures(answers, answers["single"], fd)
                        figures["nodes"] = sd.nodes_of(forest)
                        results.setdefault((design, weight, cost, stay), []).append(figures)
            print(f"fold {fold} {design} done", flush=True)

    def mean(figs: list[dict[str, Any]], b: str, k: str) -> float:
        return float(np.mean([f[b][k] for f in figs]))

    for (design, weight, cost, stay), figs in results.items():
        kinds = ("keyframe", "edit", "f1@25", "segment_end")
        streams = {
            b: " / ".join(f"{100 * mean(figs, b, k):.1f}" for k in kinds)
            + f" / {mean(figs, b, 'delay'):.1f}"
            for b in sd.BOUNDARIES
        }
        single = " / ".join(
            f"{100 * mean(figs, 'single', k):.1f}" for k in ("demo", "window_balanced", "early05")
        )
        print(
            f"| {design} w={weight} C={cost} stay={stay} | {streams['carried']} | "
            f"{streams['cut']} | {single} | {np.mean([f['nodes'] for f in figs]):.0f} |"
        )


if __name__ == "__main__":
    main()
