"""ONNX step latency of the temporal model: one keyframe of one sequence, in onnxruntime.

The network is the default temporal recipe's (``training.train_temporal``),
exported by the publisher's own path (``temporal_exports``: the step under its
contract) and run by the service's own predictor with one intra-op thread,
on the real MANIAC test demos, every step fed the state the previous step
gave. Latency does not depend on the weights' values, so the network is
freshly initialised rather than trained (a trained one has the same graph).

Three figures, medians over every step of every test demo, cycled:
``onnx``: ``session.run`` alone on a prepared window and state (batch 1);
``service_step``: ``prepare`` (featurize the newest window) + ``run``, as a
stream runs one keyframe; ``batch64``: 64 sequences' steps in one call.

    .venv/bin/python -m benchmarks.step_latency
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch

from benchmarks.common import data_root, median_seconds, save, table
from scene_graph.contract import STATE_INPUT
from service.predictors import PreparedStep, TemporalPredictor
from service.predictors.base import step_graphs
from service.runtime import _session
from training.data.maniac import ACTIONS, load_split, maniac_spec
from training.export import export_onnx
from training.publish import temporal_exports
from training.train_temporal import TEMPORAL_DEFAULT, build_temporal


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=3000, help="calls per figure")
    args = parser.parse_args()
    recipe = TEMPORAL_DEFAULT
    spec = maniac_spec(
        position_features=recipe.position_features, relation_changes=recipe.relation_changes
    )
    demos = [d.sequence for d in load_split(data_root() / "maniac", "test")]
    classes = list(ACTIONS)
    torch.manual_seed(0)
    model = build_temporal(recipe, spec, classes).eval()
    (step,) = [e for e in temporal_exports(model, spec, classes, demos[:2]) if e.key == "model"]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.onnx"
        export_onnx(step.module, step.example, path, step.contract)
        session = _session(path.read_bytes(), threads=1)
    heads = {"recognition": classes, "prediction": classes}
    predictor = TemporalPredictor(session, spec, heads, step.contract.state[0], 16, "bench")

    # Every step of every test demo, each with the state its predecessor gave.
    prepared: list[PreparedStep] = []
    keyframes = []
    for demo in demos:
        state = predictor.initial_state()
        for keyframe in demo.keyframes:
            prepared.append(predictor.prepare(state, keyframe))
            keyframes.append((state, keyframe))
            (result,) = predictor.run(prepared[-1:])
            state = result.state
    outputs = step.contract.output_names
    feeds = [
        {**graph.feeds(), STATE_INPUT: np.asarray(p.before.tensor)[np.newaxis]}
        for p, graph in zip(prepared, step_graphs(prepared, "bench"), strict=True)
    ]
    position = [0]

    def onnx_alone() -> object:
        position[0] = (position[0] + 1) % len(feeds)
        return session.run(outputs, feeds[position[0]])

    def service_step() -> object:
        position[0] = (position[0] + 1) % len(keyframes)
        state, keyframe = keyframes[position[0]]
        return predictor.run([predictor.prepare(state, keyframe)])

    batches = [prepared[i : i + 64] for i in range(0, len(prepared) - 63, 64)]

    def batch64() -> object:
        position[0] = (position[0] + 1) % len(batches)
        return predictor.run(batches[position[0]])

    figures = {
        "onnx_batch1_ms": 1000 * median_seconds(onnx_alone, args.reps),
        "service_step_batch1_ms": 1000 * median_seconds(service_step, args.reps),
        "batch64_ms_per_call": 1000 * median_seconds(batch64, max(50, args.reps // 64)),
    }
    figures["batch64_steps_per_s"] = 64 / (figures["batch64_ms_per_call"] / 1000)
    print(
        table(
            ["figure", "value"],
            [[k, f"{v:.3f}" if v < 100 else f"{v:,.0f}"] for k, v in figures.items()],
        )
    )
    save(
        "step_latency",
        {
            "steps": len(prepared),
            "state_size": model.config.state_size,
            "recipe_model": model.config.to_dict(),
            "ort_intra_op_threads": 1,
            "figures": figures,
        },
    )


if __name__ == "__main__":
    main()
