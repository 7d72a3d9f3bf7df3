"""A ``gnet cv`` unit's answers on its streams, recorded, and summarised over units.

A unit's record keeps, per boundary kind, each stream's true action index at
every keyframe and each head's answer there; :func:`summarise_streams` turns
the records of every unit into the figures of :mod:`training.streams.segmentation`
as mean and sample standard deviation over folds × seeds (percent, but the
delay, which is in keyframes). Models whose units hold no streams (a family
that does not answer them, or units recorded before streams were scored) are
left out.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from training.data.labelled import LabelledSequence
from training.demo_answers import DemoAnswers
from training.streams.chained import BOUNDARIES
from training.streams.segmentation import head_stream_figures

HORIZON = 1
"""The prediction head's target is the action this many keyframes ahead (every family's
recipe says 1, GNet's included)."""


def stream_records(
    streams: dict[str, list[LabelledSequence]],
    answers: dict[str, list[DemoAnswers]],
    classes: Sequence[str],
) -> dict[str, list[dict[str, Any]]]:
    """``{boundary: [{name, truth, steps}]}`` of the streams the model answered."""
    index = {name: i for i, name in enumerate(classes)}
    out: dict[str, list[dict[str, Any]]] = {}
    for boundary in BOUNDARIES:
        key = f"stream_{boundary}"
        if key not in answers:
            continue
        out[boundary] = [
            {
                "name": stream.name,
                "truth": [index[label] for label in stream.labels],
                "steps": answer.steps,
            }
            for stream, answer in zip(streams[key], answers[key], strict=True)
        ]
    return out


def _stat(values: Sequence[float | None], percent: bool) -> dict[str, float] | None:
    kept = [float(v) for v in values if v is not None]
    if not kept:
        return None
    runs = [100 * v for v in kept] if percent else kept
    return {
        "mean": float(np.mean(runs)),
        "std": float(np.std(runs, ddof=1)) if len(runs) > 1 else 0.0,
    }


def unit_figures(records: list[dict[str, Any]], num_classes: int) -> dict[str, Any]:
    truths = [np.asarray(r["truth"]) for r in records]
    heads = records[0]["steps"].keys()
    answers = {h: [np.asarray(r["steps"][h]) for r in records] for h in heads}
    return head_stream_figures(answers, truths, num_classes, HORIZON)


def summarise_streams(units: dict[str, list[Path]], num_classes: int) -> dict[str, Any]:
    """``{boundary: {model: {head: {figure: {mean, std}}}}}`` over each model's units."""
    out: dict[str, Any] = {b: {} for b in BOUNDARIES}
    for model, paths in units.items():
        records = [json.loads(p.read_text()).get("streams", {}) for p in paths]
        for boundary in BOUNDARIES:
            if not records or not all(boundary in r for r in records):
                continue
            per_unit = [unit_figures(r[boundary], num_classes) for r in records]
            out[boundary][model] = {
                head: {
                    figure: _stat([u[head][figure] for u in per_unit], figure != "delay")
                    for figure in per_unit[0][head]
                }
                for head in per_unit[0]
            }
    return out
