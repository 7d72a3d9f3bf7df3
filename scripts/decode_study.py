"""Issue 36, second design study: decoders that carry a segment's evidence, on validation.

Research code. Uses ``scripts/segment_design.py``'s folds, caches and scoring (validation
demos and streams of each of the 5 folds; test demos never read). For each forest
(``--forests`` trees/leaf of today's stream features) it keeps the per-keyframe
probabilities of the validation streams and demos under /tmp/seg36/probs, then scores
online decoders over them:

* ``argmax``;
* ``viterbi C``: a sticky online max-product filter. Each class keeps the best score of a
  labelling ending in it: ``s_k(t) = log p_k(t) + max(s_k(t-1), max_j s_j(t-1) - C)``; the
  answer is ``argmax_k s_k(t)``. Inside a segment the answer is the class with the most
  evidence since the segment began (for a single demo: the whole demo so far); a new class
  takes over once its evidence since the boundary beats the incumbent's by ``C``. O(K) state.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import segment_design as sd

PROBS = Path("/tmp/seg36/probs")
OWN: int | None = None
"""Stream features kept: None, both chains; else the first (decay 0.8) chain's only."""
OUT = Path("/tmp/seg36/decode")


def probabilities(fd: sd.FoldData, trees: int, leaf: int) -> dict[str, list[np.ndarray]]:
    PROBS.mkdir(parents=True, exist_ok=True)
    own = "-own" if OWN else ""
    path = PROBS / f"stream{own}-{trees}-{leaf}-f{fd.fold}s{fd.seed}.json"
    if path.exists():
        raw = json.loads(path.read_text())
        return {k: [np.asarray(p) for p in v] for k, v in raw.items()}
    tag = f"f{fd.fold}s{fd.seed}"
    sd.STREAM_WIDTH = OWN
    xs = sd.stream_feats(f"{tag}-train", fd.train_seqs)
    forest, _ = sd.fit(xs, fd.train_seqs, fd.classes, trees, leaf, fd.seed)
    out = {
        b: [sd.proba(forest, x) for x in sd.stream_feats(f"{tag}-val-{b}", fd.streams[b])]
        for b in sd.BOUNDARIES
    }
    out["single"] = [sd.proba(forest, x) for x in sd.stream_feats(f"{tag}-val-single", fd.single)]
    out["nodes"] = [np.array([sd.nodes_of(forest)])]
    path.write_text(json.dumps({k: [p.tolist() for p in v] for k, v in out.items()}))
    return out


def viterbi(p: np.ndarray, switch: float, floor: float = 0.02) -> np.ndarray:
    """Online sticky max-product answers over ``p`` (keyframes × classes)."""
    logp = np.log(floor + (1 - floor) * p)
    out = np.empty(len(p), dtype=np.int64)
    s = logp[0].copy()
    out[0] = int(s.argmax())
    for t in range(1, len(p)):
        order = np.argsort(s)
        best, second = s[order[-1]], s[order[-2]]
        other = np.full_like(s, best)
        other[order[-1]] = second  # the best score among the other classes
        s = logp[t] + np.maximum(s, other - switch)
        s -= s.max()
        out[t] = int(s.argmax())
    return out


def viterbi_starts(p: np.ndarray, switch: float, reach: int, floor: float = 0.02) -> np.ndarray:
    """Where the segment of each keyframe's answer began, as known at that keyframe: the
    keyframe the answer's best path entered its class (at most ``reach`` back)."""
    logp = np.log(floor + (1 - floor) * p)
    starts = np.zeros(len(p), dtype=np.int64)
    s = logp[0].copy()
    entered = np.zeros(len(s), dtype=np.int64)
    current, start = int(s.argmax()), 0
    for t in range(1, len(p)):
        order = np.argsort(s)
        other = np.full_like(s, s[order[-1]])
        other[order[-1]] = s[order[-2]]
        switched = other - switch > s
        s = logp[t] + np.where(switched, other - switch, s)
        s -= s.max()
        entered = np.where(switched, t, entered)
        k = int(s.argmax())
        if k != current:  # a boundary: the new segment began where k's best path entered it
            current, start = k, max(int(entered[k]), t - reach)
        starts[t] = start
    return starts


def chain_rows(keyframes: Any, starts: np.ndarray) -> np.ndarray:
    """Plain-chain features after each keyframe t over keyframes[starts[t] : t + 1]."""
    rows = np.zeros((len(starts), sd.PLAIN_FZ.num_features), dtype=np.float32)
    for start in np.unique(starts):
        ts = np.flatnonzero(starts == start)
        feats = sd.PLAIN_FZ.sequence_features(keyframes[int(start) : int(ts.max()) + 1])
        rows[ts] = feats[ts - start]
    return rows


def chain_forest(fd: sd.FoldData, trees: int, leaf: int) -> Any:
    tag = f"f{fd.fold}s{fd.seed}"
    demos = fd.train_seqs[: 3 * len(fd.training)]
    xp = [x[:, :-1] for x in sd.true_segment_feats(f"{tag}-train", fd.train_seqs)[: len(demos)]]
    forest, _ = sd.fit(xp, demos, fd.classes, trees, leaf, fd.seed)
    return forest


def two_model(
    fd: sd.FoldData,
    probs: dict[str, list[np.ndarray]],
    chain: Any,
    switch: float,
    reach: int,
    ramp: int,
    smooth: float,
) -> dict:
    """Boundaries from the stream model's sticky filter, answers from the plain chain
    restarted there (pooled with the stream model's over the segment's first ``ramp``
    keyframes), then a sticky filter of strength ``smooth`` within the segment."""

    def decode(p: np.ndarray, keyframes: Any) -> np.ndarray:
        starts = viterbi_starts(p, switch, reach)
        pc = sd.proba(chain, chain_rows(keyframes, starts))
        n = np.arange(len(p)) - starts + 1
        w = np.minimum(1.0, n / ramp)[:, None] if ramp > 0 else np.ones((len(p), 1))
        mixed = np.exp(w * np.log(0.02 + pc) + (1 - w) * np.log(0.02 + p))
        if smooth <= 0:
            return mixed.argmax(1)
        out = np.empty(len(p), dtype=np.int64)
        for t in range(len(p)):
            if t == 0 or starts[t] != starts[t - 1]:
                acc = np.zeros(p.shape[1])
            acc = smooth * acc + np.log(mixed[t] / mixed[t].sum())
            out[t] = int(acc.argmax())
        return out

    answers = {
        b: [
            decode(p, seq.sequence.keyframes)
            for p, seq in zip(probs[b], fd.streams[b], strict=True)
        ]
        for b in sd.BOUNDARIES
    }
    single = [
        decode(p, d.sequence.keyframes) for p, d in zip(probs["single"], fd.single, strict=True)
    ]
    return sd.figures(answers, single, fd)


def score(decode: Any, probs: dict[str, list[np.ndarray]], fd: sd.FoldData) -> dict:
    answers = {b: [decode(p) for p in probs[b]] for b in sd.BOUNDARIES}
    return sd.figures(answers, [decode(p) for p in probs["single"]], fd)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--folds", default="0,1,2,3,4")
    parser.add_argument("--forests", default="300-1,60-3,30-5")
    parser.add_argument("--switch", default="2,3,4,6,8")
    parser.add_argument("--two", default="", help="C,reach,ramp,smooth;... (two-model design)")
    parser.add_argument("--chain", default="60-3")
    parser.add_argument("--own", action="store_true", help="the 0.8 chain only, no context")
    args = parser.parse_args()
    global OWN
    OWN = sd.OWN_WIDTH if args.own else None
    OUT.mkdir(parents=True, exist_ok=True)
    rows: dict[str, list[dict]] = {}
    for fold in [int(f) for f in args.folds.split(",")]:
        fd = sd.load_fold(fold, 0)
        for spec in args.forests.split(","):
            trees, leaf = (int(v) for v in spec.split("-"))
            probs = probabilities(fd, trees, leaf)
            decoders: dict[str, Any] = {f"{spec} argmax": lambda p: p.argmax(1)}
            for c in (float(v) for v in args.switch.split(",")):
                decoders[f"{spec} viterbi C={c:g}"] = lambda p, c=c: viterbi(p, c)
            if args.two:
                chain = chain_forest(fd, *(int(v) for v in args.chain.split("-")))
                for combo in args.two.split(";"):
                    c, reach, ramp, smooth = (float(v) for v in combo.split(","))
                    name = (
                        f"{spec} + chain {args.chain} C={c:g} reach={reach:g} "
                        f"ramp={ramp:g} smooth={smooth:g}"
                    )
                    result = two_model(fd, probs, chain, c, int(reach), int(ramp), smooth)
                    rows.setdefault(name, []).append(result)
                    print(
                        f"  {name}: carried kf {100 * result['carried']['keyframe']:.1f} "
                        f"single {100 * result['single']['demo']:.1f}",
                        flush=True,
                    )
                decoders = {}
            for name, decode in decoders.items():
                result = score(decode, probs, fd)
                rows.setdefault(name, []).append(result)
                safe = ("own-" if OWN else "") + name.replace(" ", "_")
                (OUT / f"{safe}@f{fold}.json").write_text(json.dumps(result))
            print(f"fold {fold} {spec} done", flush=True)
    table(rows)


def table(rows: dict[str, list[dict]]) -> None:
    def m(results: list[dict], part: str, key: str, scale: float = 100) -> str:
        values = [scale * r[part][key] for r in results]
        return f"{np.mean(values):.1f}"

    print("| decoder | folds | carried kf / edit / F1@25 / end / delay | cut kf / edit / F1 | "
          "single / wb / e.5 |")  # fmt: skip
    for name, results in rows.items():
        c = " / ".join(
            m(results, "carried", k) for k in ("keyframe", "edit", "f1@25", "segment_end")
        )
        c += " / " + m(results, "carried", "delay", 1)
        u = " / ".join(m(results, "cut", k) for k in ("keyframe", "edit", "f1@25"))
        s = " / ".join(m(results, "single", k) for k in ("demo", "window_balanced", "early05"))
        print(f"| {name} | {len(results)} | {c} | {u} | {s} |", flush=True)


if __name__ == "__main__" and "--spurious-study" not in sys.argv:
    main()


def spurious_study(folds: list[int], trees: int, leaf: int, switch: float) -> None:
    """One spurious object in every keyframe of the validation demos (as ``gnet cv``'s
    robustness): its cost to the decoded single-demo answer, with the training streams
    as they are and with a spurious copy of each training stream added."""
    from scene_graph.segments import SegmentDecoder, SegmentDecoding
    from training.perturb import add_spurious_object

    decoder = None
    rows: dict[str, list[float]] = {}
    for fold in folds:
        fd = sd.load_fold(fold, 0)
        tag = f"f{fold}s0"
        sd.STREAM_WIDTH = None
        rng = np.random.default_rng([99, fold])
        labels, relation = list(sd.STREAM_FZ.spec.object_labels), sd.STREAM_FZ.spec.relations[0]
        spurious = [add_spurious_object(d, rng, labels, relation) for d in fd.single]
        x_clean = sd.stream_feats(f"{tag}-val-single", fd.single)
        x_spur = sd.stream_feats(f"{tag}-val-single-spur", spurious)
        streams = fd.train_seqs[-2 * 40 :]  # the training streams (40 of each boundary kind)
        rng = np.random.default_rng([98, fold])
        extra = [add_spurious_object(s, rng, labels, relation) for s in streams]
        xs = sd.stream_feats(f"{tag}-train", fd.train_seqs)
        x_extra = sd.stream_feats(f"{tag}-train-streams-spur", extra)
        index = {c: i for i, c in enumerate(fd.classes)}
        truth = np.array([index[d.label] for d in fd.single])
        decoder = decoder or SegmentDecoder(SegmentDecoding(switch_cost=switch), len(fd.classes))
        for kind, (rows_x, seqs) in {
            "as trained": (xs, fd.train_seqs),
            "+ spurious streams": (xs + x_extra, fd.train_seqs + extra),
        }.items():
            forest, _ = sd.fit(rows_x, seqs, fd.classes, trees, leaf, 0)
            for name, x in (("clean", x_clean), ("spurious", x_spur)):
                final = np.array([decoder.decode(sd.proba(forest, r))[-1, 0] for r in x])
                rows.setdefault(f"{kind}: {name}", []).append(float(np.mean(final == truth)))
            answers = {
                b: [
                    decoder.decode(sd.proba(forest, x))[:, 0]
                    for x in sd.stream_feats(f"{tag}-val-{b}", fd.streams[b])
                ]
                for b in sd.BOUNDARIES
            }
            single = [decoder.decode(sd.proba(forest, r))[:, 0] for r in x_clean]
            got = sd.figures(answers, single, fd)
            for b in sd.BOUNDARIES:
                for key in ("keyframe", "edit", "f1@25", "segment_end"):
                    rows.setdefault(f"{kind}: {b} {key}", []).append(got[b][key])
        print(f"fold {fold}: " + ", ".join(f"{k} {100 * v[-1]:.1f}" for k, v in rows.items()))
    for key, values in rows.items():
        print(f"| {key} | {100 * np.mean(values):.1f} ± {100 * np.std(values, ddof=1):.1f} |")


if __name__ == "__main__" and "--spurious-study" in sys.argv:
    spurious_study([0, 1, 2, 3, 4], 30, 5, 2.5)
