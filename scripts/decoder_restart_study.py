"""Issue 36, session 15: restarting the segment chain where the decoder switches.

Research code. Fits the served segments family on each fold's training demos (as
``scripts/segment_study.py`` does, fits kept under ``--models``) and answers the fold's
validation demos, the same with one spurious object, and its carried and cut streams
keyframe by keyframe, as the service would: featurise, the forests' probabilities, one
decoder step. ``MODE:MIN`` (``--modes``, comma separated): ``none`` is the served model;
``pending`` restarts the segment chain at the keyframe after a switch of the decoder
that the tracks did not mark, ``refold`` folds the switching keyframe again into a fresh
segment chain; either only where the segment that ended had lasted ``MIN`` keyframes.

    GNET_DATA_DIR=/work/shared/datasets OMP_NUM_THREADS=1 .venv/bin/python \\
        scripts/decoder_restart_study.py --modes none:0,pending:4,refold:4,refold:0 --seeds 0
"""

from __future__ import annotations

import argparse
import pickle
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import segment_design as sd
import segment_study as ss

from scene_graph.segments import SegmentDecoder
from training.data.dataset import maniac_vocabulary
from training.families.chain import chain_spec_for, fit
from training.families.chain_model import ChainRecipe
from training.families.segments import SEGMENT_OPTIONS
from training.perturb import add_spurious_object

MODELS = Path("/tmp/s15/models")


def model(fold: int, seed: int, name: str) -> Any:
    path = MODELS / f"{name}-f{fold}s{seed}.pkl"  # a fit of today's SEGMENT_OPTIONS
    if path.exists():
        return pickle.loads(path.read_bytes())
    fd = sd.load_fold(fold, seed)
    recipe = ChainRecipe(**SEGMENT_OPTIONS)
    trained = fit(
        recipe, chain_spec_for(maniac_vocabulary(), recipe), fd.classes, fd.training, seed
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps(trained))
    return trained


def answered(trained: Any, seq: Any, mode: str, least: int) -> np.ndarray:
    """The decoder's action after each keyframe of ``seq``, stepped as served."""
    featurizer, forests = trained.featurizer, trained.forests
    decoder = SegmentDecoder(trained.spec.segments, forests.num_classes)
    rule, chain = ss.Oracle(featurizer.rule), featurizer.stream
    state, decoded = featurizer.initial_state(), decoder.initial_state()
    out, pending = [], False
    for t, keyframe in enumerate(seq.sequence.keyframes):
        rows = state.reshape(chain.chains + 1, chain.own_size)
        rule.at, pending = pending and t > 0, False
        new = chain._step_chains(rows, keyframe, rule).reshape(-1)
        pair = np.stack([state, new])
        fresh = bool(featurizer.fresh(pair)[-1]) if t else True
        restarted = bool(featurizer.restarted(pair)[-1]) if t else False
        p = forests.predict_proba(featurizer.features_many(new[None]))["recognition"][0]
        before = decoded
        decoded = decoder.step(decoded, p, fresh, restarted)
        switched = t > 0 and decoded[-5] != before[-5] and not restarted
        if switched and mode != "none" and t - int(before[-4]) >= least:
            if mode == "pending":
                pending = True
            else:  # refold: the switching keyframe again, into a fresh segment chain
                rule.at = True
                new = chain._step_chains(rows, keyframe, rule).reshape(-1)
                rule.at = False
        state = new
        out.append(int(decoded[-5]))
    return np.array(out)


def unit(fold: int, seed: int, modes: list[tuple[str, int]], name: str) -> dict[Any, Any]:
    trained, fd = model(fold, seed, name), sd.load_fold(fold, seed)
    rng = np.random.default_rng([91, fold, seed])
    spec = trained.spec
    ghosts = [add_spurious_object(d, rng, spec.object_labels, spec.relations[0]) for d in fd.single]
    index = {c: i for i, c in enumerate(fd.classes)}
    out = {}
    for mode, least in modes:
        streams = {
            b: [answered(trained, s, mode, least) for s in fd.streams[b]] for b in fd.streams
        }
        figures = sd.figures(streams, [answered(trained, d, mode, least) for d in fd.single], fd)
        right = [
            answered(trained, g, mode, least)[-1] == index[d.label]
            for g, d in zip(ghosts, fd.single, strict=True)
        ]
        figures["single"]["spurious"] = float(np.mean(right))
        out[(mode, least)] = figures
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modes", default="none:0,pending:4,refold:4")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--name", default="served", help="the fits' cache name")
    args = parser.parse_args()
    modes = [(m.split(":")[0], int(m.split(":")[1])) for m in args.modes.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    units = [(f, s) for s in seeds for f in range(5)]
    with ProcessPoolExecutor(2) as pool:
        n = len(units)
        results = list(
            pool.map(
                unit, [f for f, _ in units], [s for _, s in units], [modes] * n, [args.name] * n
            )
        )
    for how in modes:
        cells = []
        for b, key in ss.ROWS:
            scale = 1 if key == "delay" else 100
            per_seed = [
                np.mean([r[how][b][key] for r, u in zip(results, units, strict=True) if u[1] == s])
                for s in seeds
            ]
            cells.append(f"{scale * np.mean(per_seed):.1f}")
        print(f"| {how[0]}:{how[1]} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
