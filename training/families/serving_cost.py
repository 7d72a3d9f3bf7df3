"""What a fitted chain-family model costs to serve, beside its accuracy in ``gnet cv``.

Three figures, measured as the service meets them:

* ``model_onnx_mb``: the exported ``model.onnx`` (the forests of both heads);
* ``loaded_mb``: the resident memory an onnxruntime session of it adds, measured in a fresh
  Python process that has imported onnxruntime (as ``gnet serve`` measures a version as it
  loads, :mod:`service.model_memory`; counted at least as the file's size, as there);
* ``step_ms``: the median of one streamed step on one core: the keyframe folded into the
  state, the features read, one onnxruntime call of one row (one intra-op thread, as the
  service's sessions), and the segment decoder's step where the model answers in segments,
  over the keyframes of the unit's test demos. Timed inside the unit, so beside whatever
  else runs (``gnet cv --jobs 2``: another unit): a figure to compare models run alike.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from scene_graph.contract import CHAIN_INPUT, HEAD_OUTPUTS, chain_contract
from scene_graph.segment_chain import Featurizer
from scene_graph.segments import SegmentDecoder
from training.data.labelled import LabelledSequence
from training.families.chain_export import export_forests
from training.families.chain_model import ChainForests

MB = 2**20
STEPS = 400
"""Steps timed (the first keyframes of the demos, in turn)."""

_LOADED = """
import os, sys
import onnxruntime as ort
def resident():
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
options = ort.SessionOptions()
options.intra_op_num_threads = 1
before = resident()
session = ort.InferenceSession(sys.argv[1], options, providers=["CPUExecutionProvider"])
print(resident() - before)
"""


def serving_cost(
    forests: ChainForests,
    featurizer: Featurizer,
    classes: list[str],
    demos: Sequence[LabelledSequence],
) -> dict[str, float]:
    contract = chain_contract(
        featurizer.num_features, {"recognition": classes, "prediction": classes}
    )
    with tempfile.TemporaryDirectory(prefix="gnet-cost-") as folder:
        path = Path(folder) / "model.onnx"
        export_forests(forests, path, contract)
        size = path.stat().st_size
        grown = int(
            subprocess.run(
                [sys.executable, "-c", _LOADED, str(path)],
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()
        )
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        step = _median_step(featurizer, len(classes), session, demos)
    return {
        "model_onnx_mb": size / MB,
        "loaded_mb": max(grown, size) / MB,
        "step_ms": 1000 * step,
    }


def _median_step(
    featurizer: Featurizer,
    classes: int,
    session: ort.InferenceSession,
    demos: Sequence[LabelledSequence],
) -> float:
    segments = featurizer.spec.segments
    decoder = SegmentDecoder(segments, classes) if segments is not None else None
    outputs = [HEAD_OUTPUTS["recognition"]]
    times: list[float] = []
    while len(times) < STEPS and demos:
        for demo in demos:
            state = featurizer.initial_state()
            decoded = decoder.initial_state() if decoder is not None else None
            for keyframe in demo.sequence.keyframes:
                started = time.perf_counter()
                state = featurizer.step(state, keyframe)
                row = featurizer.features(state)[None]
                heads = session.run(outputs, {CHAIN_INPUT: row})
                if decoder is not None and decoded is not None:
                    restart = bool(featurizer.restarted(state[None])[0])
                    decoded = decoder.step(decoded, np.asarray(heads[0])[0], True, restart)
                times.append(time.perf_counter() - started)
            if len(times) >= STEPS:
                break
    return statistics.median(times) if times else float("nan")


def summary(costs: Sequence[dict[str, float]]) -> dict[str, Any]:
    """Mean and sample std of each figure over a model's units (JSON-ready)."""
    out: dict[str, Any] = {}
    for key in ("model_onnx_mb", "loaded_mb", "step_ms"):
        values = [c[key] for c in costs if key in c]
        if values:
            std = statistics.stdev(values) if len(values) > 1 else 0.0
            out[key] = {"mean": statistics.fmean(values), "std": std, "n": len(values)}
    return out
