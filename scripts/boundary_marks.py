"""Issue 36, session 12: what marks the boundaries the turnover rule misses.

Research code. For every keyframe of the folds' validation ``carried`` streams
(``scripts/segment_design.py``'s, seeds ``--seeds``) that the served segment chain
does not restart at, and for every keyframe inside the 96 training and validation
demos of fold 0 (test demos are never read): the tracks new and gone at it (3: three
or more) and whether no hand is in it; counted at true boundaries, at other stream
keyframes and inside demos. A rule that marks boundaries must count nothing in the
last two columns.

    GNET_DATA_DIR=/work/shared/datasets .venv/bin/python scripts/boundary_marks.py \\
        --seeds 0,1 --rule '{"min_one_way": 4}'
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import segment_design as sd

from scene_graph.segment_chain import SegmentChainFeaturizer
from scene_graph.turnover import Turnover, changed_tracks
from training.data.dataset import maniac_vocabulary
from training.families.chain import chain_spec_for
from training.families.chain_model import ChainRecipe
from training.families.segments import SEGMENT_OPTIONS


def marks(featurizer: SegmentChainFeaturizer, hands: set[str], seq: Any) -> list[tuple]:
    """Per keyframe: (new, gone, no hand in it, restarted)."""
    chain, state, out = featurizer.stream, featurizer.initial_state(), []
    for keyframe in seq.sequence.keyframes:
        before = chain.slots_of(state[: chain.state_size])
        state = featurizer.step(state, keyframe)
        new, gone = changed_tracks(before, chain.slots_of(state[: chain.state_size]))
        handless = not any(node.label in hands for node in keyframe.nodes)
        out.append((new, gone, handless, bool(featurizer.restarted(state[None])[0])))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--rule", default="{}", help="the Turnover fields that restart (JSON)")
    args = parser.parse_args()
    spec = chain_spec_for(maniac_vocabulary(), ChainRecipe(**SEGMENT_OPTIONS))
    spec = spec.model_copy(update={"segment_chain": Turnover(**json.loads(args.rule))})
    featurizer = SegmentChainFeaturizer(spec)
    hands = set(spec.hand_labels)

    def key(new: int, gone: int, handless: bool) -> tuple[int, int, bool]:
        return min(new, 3), min(gone, 3), handless

    at, other, inside = Counter[tuple](), Counter[tuple](), Counter[tuple]()
    for seed in map(int, args.seeds.split(",")):
        for fold in range(5):
            for stream in sd.load_fold(fold, seed).streams["carried"]:
                rows = marks(featurizer, hands, stream)
                for t in range(1, len(rows)):
                    new, gone, handless, restarted = rows[t]
                    if not restarted:
                        boundary = stream.labels[t] != stream.labels[t - 1]
                        (at if boundary else other)[key(new, gone, handless)] += 1
    fold0 = sd.load_fold(0, 0)
    for demo in fold0.training + fold0.single:
        for new, gone, handless, _ in marks(featurizer, hands, demo)[1:]:
            inside[key(new, gone, handless)] += 1
    print(f"rule {args.rule}: {sum(at.values())} boundaries not marked, seeds {args.seeds}")
    print("| new | gone | no hand | boundaries | other stream keyframes | inside demos |")
    print("|---|---|---|---|---|---|")
    for k in sorted(set(at) | set(other), key=lambda k: (-at[k], -other[k])):
        if at[k] or other[k] > 50:
            hand = "yes" if k[2] else "no"
            print(f"| {k[0]} | {k[1]} | {hand} | {at[k]} | {other[k]} | {inside[k]} |")


if __name__ == "__main__":
    main()
