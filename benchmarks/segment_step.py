"""The segment model against today's stream model, in the service's own predictor: one
streamed step and one whole-demo ``/predict``, with each one's size and footprint.

Both models are fitted here on MANIAC's training demos (seed 0) by their ``gnet cv``
recipes (``training/families/stream.py``, ``training/families/segments.py``),
exported by the publisher's path behind the parity gate, and run by
``ChainPredictor`` in an onnxruntime session of one intra-op thread, one after the
other in this process, so the ratio is of one run on one machine:

``step``: ``prepare`` + ``run`` of one keyframe, each fed the state its
predecessor gave, over every keyframe of every test demo, cycled (the segment
model's decoder step included); ``predict``: ``predict_sequences`` of one whole
test demo, cycled over the test demos (the segment model reads its heads after
every keyframe, the stream model after the last); ``model_onnx_mb``: the file.
(The loaded footprint is what ``gnet serve`` measures as a version loads, in a
process of its own: ``tests/test_segment_serving.py`` prints it; measured here,
one model after the other, the second reuses what the first freed.)

``--baseline-tree DIR`` measures the stream model of another checkout (a worktree of
the commit before a change) in the same run, first, by the same code of that tree, so
"at least as fast as the stream model was" is a ratio of one run.

The machine must be quiet: the load at the start is printed and saved, and above 1
nothing is saved unless ``--force``.

    .venv/bin/python -m benchmarks.segment_step [--baseline-tree /tmp/base]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

from benchmarks.chain_step import gated_chain
from benchmarks.common import cycling, data_root, guard, median_seconds, save, table
from training.data.maniac import load_maniac
from training.families.chain import CHAIN_DEFAULT
from training.families.segments import SEGMENT_OPTIONS
from training.families.stream import STREAM_OPTIONS

MB = 2**20
MODELS = {"stream": STREAM_OPTIONS, "segments": SEGMENT_OPTIONS}


def measured(name: str, options: dict[str, Any], sequences: Any, reps: int) -> dict[str, Any]:
    recipe = CHAIN_DEFAULT.with_overrides(**options)
    model = gated_chain(recipe, sequences)
    predictor = model.predictor(name)
    demos = [d.sequence for d in sequences["test"]]
    steps = []
    for demo in demos:
        state = predictor.initial_state()
        for keyframe in demo.keyframes:
            steps.append((state, keyframe))
            (result,) = predictor.run([predictor.prepare(state, keyframe)])
            state = result.state
    step = cycling(lambda item: predictor.run([predictor.prepare(*item)]), steps)
    predict = cycling(lambda demo: predictor.predict_sequences([demo]), demos)
    return {
        "trees": recipe.trees,
        "min_samples_leaf": recipe.min_samples_leaf,
        "model_onnx_mb": len(model.onnx) / MB,
        "step_ms": 1000 * median_seconds(step, reps),
        "predict_ms": 1000 * median_seconds(predict, max(100, reps // 10)),
        "median_demo_keyframes": statistics.median(len(d.keyframes) for d in demos),
    }


BASELINE = """
import json, sys
from benchmarks.common import data_root
from benchmarks.segment_step import MODELS, measured
from training.data.maniac import load_maniac
print(json.dumps(measured("stream", MODELS["stream"], load_maniac(data_root()), int(sys.argv[1]))))
"""


def baseline_stream(tree: Path, reps: int) -> dict[str, Any]:
    """The stream model measured by ``tree``'s own code, in a process of its own."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run(
        [sys.executable, "-c", BASELINE, str(reps)],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=tree, capture_output=True, text=True
    ).stdout.strip()
    return {"tree": str(tree), "commit": commit, **json.loads(done.stdout.splitlines()[-1])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=2000, help="steps timed per model")
    parser.add_argument("--force", action="store_true", help="save even on a loaded machine")
    parser.add_argument("--baseline-tree", type=Path, help="a checkout whose stream model to time")
    args = parser.parse_args()
    at_start = guard(args.force)
    baseline = baseline_stream(args.baseline_tree, args.reps) if args.baseline_tree else None
    sequences = load_maniac(data_root())
    figures = {
        name: measured(name, options, sequences, args.reps) for name, options in MODELS.items()
    }
    ratios = {
        "step_segments_over_stream": figures["segments"]["step_ms"] / figures["stream"]["step_ms"],
        "predict_segments_over_stream": figures["segments"]["predict_ms"]
        / figures["stream"]["predict_ms"],
    }
    if baseline is not None:
        figures["stream (baseline)"] = baseline
        for name in MODELS:
            for what in ("step", "predict"):
                ratios[f"{what}_{name}_over_baseline_stream"] = (
                    figures[name][f"{what}_ms"] / baseline[f"{what}_ms"]
                )
    keys = ["trees", "model_onnx_mb", "step_ms", "predict_ms"]
    print(
        table(
            ["model", *keys],
            [[name, *(f"{f[k]:.3g}" for k in keys)] for name, f in figures.items()],
        )
    )
    print({k: round(v, 3) for k, v in ratios.items()})
    save(
        "segment_step",
        {"ort_intra_op_threads": 1, "models": figures, "ratios": ratios},
        at_start,
    )


if __name__ == "__main__":
    main()
