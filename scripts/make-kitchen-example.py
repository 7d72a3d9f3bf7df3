"""Write examples/kitchen/: made-up demos of a kitchen robot, in the API's own JSON.

Three actions of a ``Gripper`` with a ``Mug``, a ``Table`` and a ``Shelf``
(object and action names none of MANIAC's): ``pick`` (the mug leaves the
table in the gripper), ``place`` (the mug, held, comes to rest on the shelf,
then the gripper lets go) and ``push`` (the gripper slides the mug along the
table). Five demos of each, with their own track ids, lengths and jittered
positions, drawn from a fixed seed, so the folder is the same on every run.
Small enough that every family trains on it in seconds (tests/test_folder_datasets.py).

    python scripts/make-kitchen-example.py [OUT]    # default examples/kitchen
"""

from __future__ import annotations

import json
import random
import sys
from pathlib import Path

ACTIONS = ("pick", "place", "push")
OBJECTS = ("Gripper", "Mug", "Table", "Shelf")
DEMOS = 5


def _keyframes(action: str, rng: random.Random) -> list[dict[str, object]]:
    ids = dict(zip(OBJECTS, rng.sample(range(1, 50), len(OBJECTS)), strict=True))
    mug = [0.5 + rng.uniform(-0.05, 0.05), 0.4, 1.0]
    gripper = [0.2, 0.8, 1.0]
    table, shelf = [0.5, 0.2, 1.0], [0.9, 0.7, 1.0]

    def frame(contacts: list[tuple[str, str]], apart: list[tuple[str, str]]) -> dict[str, object]:
        positions = {"Gripper": gripper, "Mug": mug, "Table": table, "Shelf": shelf}
        nodes = [
            {
                "id": ids[o],
                "label": o,
                "position": [round(c + rng.uniform(-0.01, 0.01), 4) for c in positions[o]],
            }
            for o in OBJECTS
        ]
        edges = [
            {"source": ids[a], "target": ids[b], "relation": relation}
            for pairs, relation in ((contacts, "touching"), (apart, "apart"))
            for a, b in pairs
        ]
        return {"nodes": nodes, "edges": edges}

    frames = []
    if action == "pick":
        frames.append(frame([("Mug", "Table")], [("Gripper", "Mug")]))
        gripper = [mug[0], 0.5, 1.0]
        frames.append(frame([("Mug", "Table"), ("Gripper", "Mug")], []))
        for _ in range(rng.randint(1, 3)):
            mug, gripper = [mug[0], mug[1] + 0.1, 1.0], [mug[0], mug[1] + 0.2, 1.0]
            frames.append(frame([("Gripper", "Mug")], [("Mug", "Table")]))
    elif action == "place":
        mug, gripper = [0.85, 0.9, 1.0], [0.85, 1.0, 1.0]
        frames.append(frame([("Gripper", "Mug")], [("Mug", "Shelf")]))
        for _ in range(rng.randint(0, 2)):
            mug, gripper = [0.88, 0.85, 1.0], [0.88, 0.95, 1.0]
            frames.append(frame([("Gripper", "Mug")], [("Mug", "Shelf")]))
        mug = [0.9, 0.78, 1.0]
        frames.append(frame([("Gripper", "Mug"), ("Mug", "Shelf")], []))
        gripper = [0.9, 1.1, 1.0]
        frames.append(frame([("Mug", "Shelf")], [("Gripper", "Mug")]))
    else:
        frames.append(frame([("Mug", "Table")], [("Gripper", "Mug")]))
        gripper = [mug[0] - 0.1, mug[1], 1.0]
        for _ in range(rng.randint(2, 4)):
            mug, gripper = [mug[0] + 0.1, mug[1], 1.0], [mug[0], mug[1], 1.0]
            frames.append(frame([("Mug", "Table"), ("Gripper", "Mug")], []))
    return frames


def main(out: Path) -> None:
    rng = random.Random(20)
    out.mkdir(parents=True, exist_ok=True)
    for action in ACTIONS:
        for n in range(1, DEMOS + 1):
            name = f"{action}_{n:02d}"
            body = {
                "keyframes": _keyframes(action, rng),
                "source": {"dataset": "kitchen", "demo": name, "action": action},
            }
            (out / action).mkdir(exist_ok=True)
            (out / action / f"{name}.json").write_text(json.dumps(body) + "\n")
    declaration = {
        "name": "kitchen",
        "object_labels": list(OBJECTS),
        "relations": ["touching"],
        "null_relations": ["apart"],
        "actions": list(ACTIONS),
        "hand_labels": ["Gripper"],
        "tool_labels": [],
        "folds": 3,
    }
    (out / "dataset.json").write_text(json.dumps(declaration, indent=2) + "\n")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("examples/kitchen"))
