"""Issue 36, session 11: the segment chain also restarted where the margin decoder switches.

Research code (results/segment-design.md, session 11). The served family fitted on each
fold's training demos (``scripts/segment_design.py``'s folds), its validation demos and
streams answered online keyframe by keyframe as the service answers them; with ``switch``,
where the decoder's answer changes (not at a turnover) the keyframe is replayed into a fresh
segment row (O(1)) once the segment has lasted ``MIN`` keyframes; ``none`` reproduces the
served figures.

    GNET_DATA_DIR=/work/shared/datasets OMP_NUM_THREADS=1 PYTHONPATH=. \
        .venv/bin/python scripts/switch_restart_study.py switch 3 0
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import segment_design as sd
from segment_study import ROWS, Oracle

from scene_graph.segments import SegmentDecoder, SegmentDecoding
from training.data.dataset import maniac_vocabulary
from training.families.chain import chain_spec_for, fit
from training.families.chain_model import ChainRecipe, product
from training.families.segments import SEGMENT_OPTIONS

W, C = 0.25, 0.4


def run_seq(trained: Any, seq: Any, mode: str, min_len: int) -> np.ndarray:
    fz = trained.featurizer
    forests = trained.forests
    split = forests.stream_features
    chain = fz.stream
    rule = Oracle(fz.rule)
    dec = SegmentDecoder(SegmentDecoding(switch_cost=C, rule="margin"), forests.num_classes)
    state, dstate = fz.initial_state(), dec.initial_state()
    out = []
    seg_len = 0
    for t, kf in enumerate(seq.sequence.keyframes):
        rows = state.reshape(chain.chains + 1, chain.own_size)
        rule.at = False
        new = chain._step_chains(rows, kf, rule).reshape(-1)
        s = new[None]
        x = fz.features_many(s)
        p = product(
            forests._proba(forests.segment, x[:, split:]),
            forests._proba(forests.forests["recognition"], x[:, :split]),
            W,
        )[0]
        fresh = bool(fz.fresh(np.stack([state, new]))[1]) if t > 0 else True
        restart = bool(fz.restarted(s)[0])
        before = int(dstate[-5]) if t > 0 else -1
        dstate = dec.step(dstate, p, fresh, restart)
        now = int(dstate[-5])
        seg_len = 1 if restart else seg_len + 1
        if (
            mode == "switch"
            and t > 0
            and fresh
            and not restart
            and now != before
            and seg_len >= min_len
        ):
            rule.at = True
            new = chain._step_chains(rows, kf, rule).reshape(-1)
            seg_len = 1
        state = new
        out.append(now)
    return np.array(out)


def fold(args: tuple[int, int, str, int]) -> dict[str, Any]:
    f, seed, mode, min_len = args
    fd = sd.load_fold(f, seed)
    recipe = ChainRecipe(**SEGMENT_OPTIONS)
    trained = fit(
        recipe, chain_spec_for(maniac_vocabulary(), recipe), fd.classes, fd.training, seed
    )
    answers = {b: [run_seq(trained, s, mode, min_len) for s in fd.streams[b]] for b in fd.streams}
    single = [run_seq(trained, d, mode, min_len) for d in fd.single]
    return sd.figures(answers, single, fd)


if __name__ == "__main__":
    mode, min_len = sys.argv[1], int(sys.argv[2])
    seeds = [int(s) for s in sys.argv[3].split(",")]
    with ProcessPoolExecutor(2) as pool:
        figs = list(pool.map(fold, [(f, s, mode, min_len) for s in seeds for f in range(5)]))
    keys = [row for row in ROWS if row != ("single", "spurious")]
    print(
        mode,
        min_len,
        seeds,
        " | ".join(
            f"{b[:3]}.{k}: {np.mean([g[b][k] for g in figs]) * (1 if k == 'delay' else 100):.1f}"
            for b, k in keys
        ),
    )
