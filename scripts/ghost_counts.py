"""Issue 36, session 13: why a spurious object is not read as erratic, from the raw graphs.

Research code. Each MANIAC demo gets one ghost (``training/perturb.py``'s
``add_spurious_object``, seed 5); the erratic rule's three counts (contact onsets,
keyframes in contact, distinct partners; ``scene_graph/chain_readout.py``) are taken on
the scene graphs themselves, not on the chain's slots, so this approximates what the
chain reads. Prints how many ghosts meet the rule and why the others do not.

    GNET_DATA_DIR=/work/shared/datasets PYTHONPATH=. .venv/bin/python scripts/ghost_counts.py
"""

from __future__ import annotations

import collections
import os
from pathlib import Path

import numpy as np

from scene_graph.chain_spec import ERRATIC_HOLD, ERRATIC_PARTNERS
from training.data.dataset import maniac_dataset
from training.families.chain import CHAIN_DEFAULT, chain_spec_for
from training.families.segments import SEGMENT_OPTIONS
from training.perturb import add_spurious_object


def main() -> None:
    dataset = maniac_dataset(Path(os.environ.get("GNET_DATA_DIR", "/work/shared/datasets")))
    spec = chain_spec_for(dataset.vocabulary, CHAIN_DEFAULT.with_overrides(**SEGMENT_OPTIONS))
    onsets_needed = spec.erratic_onsets or 0
    demos = [d for split in dataset.splits.values() for d in split]
    rng = np.random.default_rng(5)
    why: collections.Counter[str] = collections.Counter()
    flagged = 0
    for demo in demos:
        ghosted = add_spurious_object(demo, rng, spec.object_labels, spec.relations[0])
        ghost = max(n.id for k in ghosted.sequence.keyframes for n in k.nodes)
        before: set[int] = set()
        onsets = held = 0
        partners: set[int] = set()
        for keyframe in ghosted.sequence.keyframes:
            now = {e.source for e in keyframe.edges if e.target == ghost}
            onsets, held = onsets + len(now - before), held + len(now)
            partners |= now
            before = now
        tracks = len({n.id for k in demo.sequence.keyframes for n in k.nodes})
        reasons = []
        if onsets < onsets_needed:
            reasons.append(f"onsets < {onsets_needed}")
        if held > ERRATIC_HOLD * onsets:
            reasons.append("held too long")
        if len(partners) < ERRATIC_PARTNERS:
            reasons.append(f"partners < {ERRATIC_PARTNERS} (demo of {tracks} tracks)")
        if reasons:
            why[" & ".join(reasons)] += 1
        else:
            flagged += 1
    print(f"ghosts meeting the erratic rule: {flagged} of {len(demos)}")
    for reason, count in why.most_common():
        print(count, reason)


if __name__ == "__main__":
    main()
