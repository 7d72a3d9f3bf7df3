"""``gnet cv``'s stream section: the segmentation table, and a timeline per family.

The timeline draws the first streams of fold 0, seed 0: the true segments above,
the recognition head's answer after every keyframe below, one colour per action
(``timeline-<boundary>-<model>.png`` beside the confusion matrices).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from training.streams.chained import BOUNDARIES, STREAMS_PER_FOLD

SHOWN = 3
COLUMNS = (
    ("keyframe", "keyframe"),
    ("keyframe_balanced", "kf_bal."),
    ("edit", "edit"),
    ("f1@10", "F1@10"),
    ("f1@25", "F1@25"),
    ("f1@50", "F1@50"),
    ("segment_end", "segment end"),
    ("delay", "delay (kf)"),
    ("settled", "settled"),
)


def _cell(figure: dict[str, float] | None) -> str:
    return "—" if figure is None else f"{figure['mean']:.1f} ± {figure['std']:.1f}"


def streams_markdown(streams: dict[str, Any]) -> str:
    lines = [
        "## Streams: each fold's test demos chained (training/streams/)",
        "",
        f"{STREAMS_PER_FOLD} streams of each kind per unit, each 4–6 test demos of different "
        "actions in a seeded random order. `cut`: every track of the next demo is new; "
        "`carried`: the hand and each object whose class the previous demo ended with keep "
        "their track. Recognition head, mean ± std over folds × seeds, % (delay: median "
        "keyframes from a boundary until the answer is the new action for good). "
        "`next action`: the prediction head's share right on the coming action in the last "
        "keyframe before each boundary.",
        "",
    ]
    for boundary in BOUNDARIES:
        models = streams.get(boundary, {})
        if not models:
            continue
        lines += [
            f"### {boundary}",
            "",
            "| model | " + " | ".join(title for _, title in COLUMNS) + " | next action |",
            "|---|" + "---|" * (len(COLUMNS) + 1),
        ]
        for model, heads in models.items():
            figures = heads["recognition"]
            cells = [_cell(figures.get(key)) for key, _ in COLUMNS]
            upcoming = heads.get("prediction", {}).get("next_action")
            lines.append(f"| {model} | " + " | ".join(cells) + f" | {_cell(upcoming)} |")
        lines.append("")
    return "\n".join(lines)


def plot_timelines(out: Path, classes: list[str]) -> None:
    colours = plt.get_cmap("tab10")
    for unit in sorted((out / "units").glob("*/fold0-seed0.json")):
        record = json.loads(unit.read_text())
        for boundary, streams in record.get("streams", {}).items():
            shown = streams[:SHOWN]
            fig, axes = plt.subplots(len(shown), 1, figsize=(12, 1.3 * len(shown) + 0.6))
            for ax, stream in zip(np.atleast_1d(axes), shown, strict=True):
                rows = (np.asarray(stream["truth"]), np.asarray(stream["steps"]["recognition"]))
                for y, labels in zip((1, 0), rows, strict=True):
                    ax.bar(
                        np.arange(len(labels)),
                        0.8,
                        bottom=y - 0.4,
                        width=1.0,
                        color=[colours(int(c) % 10) for c in labels],
                    )
                ax.set(yticks=[0, 1], yticklabels=["answered", "true"], xlim=(0, len(rows[0])))
                ax.set_title(stream["name"], fontsize=8, loc="left")
            handles = [
                plt.Rectangle((0, 0), 1, 1, color=colours(i % 10)) for i in range(len(classes))
            ]
            fig.legend(handles, classes, ncol=len(classes), loc="lower center", fontsize=7)
            fig.suptitle(f"{record['model']}, {boundary} streams (fold 0, seed 0)", fontsize=9)
            fig.tight_layout(rect=(0, 0.06, 1, 1))
            fig.savefig(out / f"timeline-{boundary}-{record['model']}.png", dpi=100)
            plt.close(fig)
