"""The report of a family answering at every keyframe (temporal, chain, wl, sec): the
figures of :mod:`training.demo_answers` per split and head (``metrics.json``), ``report.md``
and the demo-level confusion plots. One writer: each family adds its own title and note.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from training.data.maniac import ACTIONS
from training.demo_answers import HEADS, DemoAnswers, demo_confusion, head_figures
from training.metrics import confusion_matrix

CLASSES = list(ACTIONS)


def split_metrics(answers: list[DemoAnswers], classes: int = len(CLASSES)) -> dict[str, Any]:
    """``{head: {window, window_balanced, balanced, demo, demo_balanced, early, confusion,
    demo_confusion}}`` over ``classes`` actions; ``confusion`` counts steps (as GNet's counts
    windows)."""
    out = {}
    for head in HEADS:
        figures = head_figures(answers, head, classes)
        figures["balanced"] = figures["window_balanced"]  # the name metrics.json had
        truth = np.concatenate([np.full(len(a.steps[head]), a.label) for a in answers])
        steps = np.concatenate([np.asarray(a.steps[head]) for a in answers])
        figures["confusion"] = confusion_matrix(truth, steps, classes).tolist()
        figures["demo_confusion"] = demo_confusion(answers, head, classes).tolist()
        out[head] = figures
    return out


def sequence_report(metrics: dict[str, Any], title: str = "Temporal GNet", note: str = "") -> str:
    """``report.md`` of a family answering at every keyframe (temporal, chain): ``title``,
    the best epoch where ``metrics`` has one, ``note`` (e.g. which demos it was fit on)."""
    epoch = f", best epoch {metrics['best_epoch']}" if "best_epoch" in metrics else ""
    lines = [
        f"# {title} on {metrics['dataset']}: seed {metrics['seed']}{epoch}",
        "",
        *([note, ""] if note else []),
        f"Trained in {metrics['seconds']:.1f} s. `window`: every keyframe's answer; `demo`: the "
        "answer after the last keyframe; `early f`: demos right after a fraction f.",
        "",
        "| head | split | window | window_bal. | demo | demo_bal. | early 0.1 | early 0.5 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for split, heads in metrics["splits"].items():
        for head, m in heads.items():
            cells = [m["window"], m["window_balanced"], m["demo"], m["demo_balanced"]]
            cells += [m["early"]["0.1"], m["early"]["0.5"]]
            lines.append(
                f"| {head} | {split} | " + " | ".join(f"{100 * c:.1f}" for c in cells) + " |"
            )
    return "\n".join(lines) + "\n"


def plot_confusions(metrics: dict[str, Any], out: Path, plot: Any) -> None:
    """One PNG per split and head of the demo-level confusion, as GNet's report has."""
    for split, heads in metrics["splits"].items():
        for head, m in heads.items():
            matrix = np.array(m["demo_confusion"])
            path = out / f"confusion_{split}_{head}.png"
            plot(matrix, metrics["classes"], f"{head}, {split} (demos)", path)
