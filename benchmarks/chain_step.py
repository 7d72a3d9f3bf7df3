"""One streamed step of the served ``chain`` model: featurisation plus onnxruntime, batch 1.

The forests are the default chain recipe's (``training.families.chain``), fitted
on MANIAC's training demos with seed 0 and exported by the publisher's own path
(``export_forests``, behind the same parity gate), then run by the service's own
predictor (``ChainPredictor``) in an onnxruntime session of one intra-op thread,
on every keyframe of every test demo, each step fed the state its predecessor
gave. Figures are medians over those steps, cycled:

``featurize``: ``prepare`` alone (the state update and the feature read-out);
``onnx``: ``session.run`` on one prepared feature row; ``service_step``:
``prepare`` + ``run``, what a stream runs for one keyframe; ``batch64``: 64
sequences' prepared steps in one ``run``.

The machine must be quiet: the load average at the start is printed and saved,
and above 1 nothing is saved unless ``--force`` (then with a warning in the JSON).

    .venv/bin/python -m benchmarks.chain_step
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.common import data_root, median_seconds, save, table
from scene_graph.chain_spec import ChainSpec
from scene_graph.contract import CHAIN_INPUT, GraphContract, chain_contract
from scene_graph.segment_chain import Featurizer, chain_featurizer
from service.predictors import ChainPredictor, PreparedStep
from service.runtime import _session
from training.data.labelled import LabelledSequence
from training.data.maniac import ACTIONS, load_maniac
from training.families.chain import CHAIN_DEFAULT, chain_spec, fit
from training.families.chain_export import check_prefixes, export_forests
from training.families.chain_model import ChainRecipe


@dataclass(frozen=True)
class GatedChain:
    """A chain model fitted on MANIAC's training demos (seed 0), exported and gated as the
    publisher does, ready for the service's predictor."""

    spec: ChainSpec
    heads: dict[str, list[str]]
    contract: GraphContract
    featurizer: Featurizer
    onnx: bytes

    def predictor(self, name: str) -> ChainPredictor:
        """The service's predictor over an onnxruntime session of one intra-op thread."""
        return ChainPredictor(_session(self.onnx, threads=1), self.spec, self.heads, 16, name)


def gated_chain(recipe: ChainRecipe, sequences: dict[str, list[LabelledSequence]]) -> GatedChain:
    """``recipe`` fitted on the training demos, behind the parity gate on every prefix of
    every test demo."""
    classes = list(ACTIONS)
    spec = chain_spec(recipe)
    trained = fit(recipe, spec, classes, sequences["training"], seed=0)
    featurizer = chain_featurizer(spec)
    heads = {"recognition": classes, "prediction": classes}
    contract = chain_contract(featurizer.num_features, heads)
    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / "model.onnx"
        export_forests(trained.forests, path, contract)
        rows = [featurizer.sequence_features(d.sequence.keyframes) for d in sequences["test"]]
        gate = check_prefixes(trained.forests, path, contract, rows)
        assert gate.passed, gate
        return GatedChain(spec, heads, contract, featurizer, path.read_bytes())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=3000, help="calls per figure")
    parser.add_argument("--force", action="store_true", help="save even on a loaded machine")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    print(f"load average at start: {load:.2f}")
    if load > 1 and not args.force:
        sys.exit(f"the machine is busy (load {load:.2f} > 1): nothing measured (--force to)")
    sequences = load_maniac(data_root())
    model = gated_chain(CHAIN_DEFAULT, sequences)
    featurizer, contract, model_bytes = model.featurizer, model.contract, len(model.onnx)
    demos = [d.sequence for d in sequences["test"]]
    predictor = model.predictor("bench")
    session = predictor.session

    prepared: list[PreparedStep] = []
    keyframes = []
    for demo in demos:
        state = predictor.initial_state()
        for keyframe in demo.keyframes:
            keyframes.append((state, keyframe))
            prepared.append(predictor.prepare(state, keyframe))
            (result,) = predictor.run(prepared[-1:])
            state = result.state
    outputs = contract.output_names
    size = featurizer.state_size  # a step's state: the featurization's, then the decoder's

    def features(step: PreparedStep) -> np.ndarray:
        assert step.after is not None
        return featurizer.features(step.after[:size])

    feeds = [{CHAIN_INPUT: features(p)[np.newaxis]} for p in prepared]
    position = [0]

    def advance(items: Sequence[object]) -> int:
        position[0] = (position[0] + 1) % len(items)
        return position[0]

    def featurize() -> object:  # the state update and the feature read-out (run reads it)
        state, keyframe = keyframes[advance(keyframes)]
        return features(predictor.prepare(state, keyframe))

    def onnx_alone() -> object:
        return session.run(outputs, feeds[advance(feeds)])

    def service_step() -> object:
        state, keyframe = keyframes[advance(keyframes)]
        return predictor.run([predictor.prepare(state, keyframe)])

    batches = [prepared[i : i + 64] for i in range(0, len(prepared) - 63, 64)]

    def batch64() -> object:
        return predictor.run(batches[advance(batches)])

    figures = {
        "featurize_batch1_ms": 1000 * median_seconds(featurize, args.reps),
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
        "chain_step",
        {
            "steps": len(prepared),
            "features": featurizer.num_features,
            "state_floats": featurizer.state_size,
            "trees": CHAIN_DEFAULT.trees,
            "model_onnx_bytes": model_bytes,
            "ort_intra_op_threads": 1,
            "load_average_at_start": load,
            "forced_on_a_busy_machine": load > 1,
            "figures": figures,
        },
    )


if __name__ == "__main__":
    main()
