"""MANIAC loader: ``<split>/<ACTION>_SECs/<Action>_<NN>/GraphML.xml`` to labelled sequences.

Each GraphML file is one demonstration. ``<ReplaceObject>`` maps segment ids to
object classes; segments mapped to ``null`` are noise and are dropped with
their edges. Relations are renamed to the contract's snake case
(``Touching`` → ``touching``, ``NoConnection`` → ``no_connection``); the
latter stays in the keyframe as given and featurization drops it, so a demo
written out as request JSON is the data as recorded. Each node carries its
segment's 3D position (``pos_X/pos_Y/pos_Z``), filled in where depth is missing.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from scene_graph import Edge, InputSpec, Keyframe, Node, Sequence
from training.data.errors import DatasetError
from training.data.labelled import LabelledSequence

SPLITS = ("training", "validation", "test")
ACTIONS = (
    "chopping",
    "cutting",
    "hiding",
    "pushing",
    "put_on_top",
    "stirring",
    "take_down",
    "uncover",
)
OBJECT_LABELS = (
    "Apple",
    "Arm",
    "Ball",
    "Banana",
    "Body",
    "Bowl",
    "Box",
    "Bread",
    "Carrot",
    "Chopper",
    "Cucumber",
    "Cup",
    "Hand",
    "Knife",
    "Liquid",
    "Pepper",
    "Plate",
    "Sausage",
    "Slice",
    "Spoon",
)
NULL_OBJECT = "null"
RELATIONS = {"Touching": "touching", "NoConnection": "no_connection"}
WINDOW = 4


def maniac_spec(
    window: int = WINDOW,
    temporal_edges: bool = True,
    position_features: bool = False,
    relation_changes: bool = False,
    node_positions: bool = False,
) -> InputSpec:
    """The input spec of a MANIAC model."""
    return InputSpec(
        object_labels=list(OBJECT_LABELS),
        relations=["touching"],
        null_relations=["no_connection"],
        window=window,
        temporal_edges=temporal_edges,
        symmetric=True,
        position_features=position_features,
        relation_changes=relation_changes,
        node_positions=node_positions,
    )


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def _int_attribute(element: ET.Element, name: str, path: Path) -> int:
    value = element.get(name)
    if value is None:
        raise DatasetError(path, f"<{element.tag}> without attribute {name!r}")
    try:
        return int(value)
    except ValueError:
        raise DatasetError(path, f"<{element.tag} {name}={value!r}> is not an integer") from None


def _position(element: ET.Element, path: Path) -> tuple[float, float, float] | None:
    """``pos_X, pos_Y, pos_Z`` of a ``<Node>``, or None when it has none."""
    values = [element.get(f"pos_{axis}") for axis in "XYZ"]
    if all(v is None for v in values):
        return None
    try:
        x, y, z = (float(v) for v in values if v is not None)
    except ValueError:
        raise DatasetError(path, f"<Node> position {values} is not three numbers") from None
    return x, y, z


def _fill_positions(keyframes: list[Keyframe]) -> list[Keyframe]:
    """Give every node recorded with a position one in the demo's own unit.

    43 demos are recorded in *pixels*: every node has ``pos_Z = 0`` and its
    image coordinates in ``pos_X``/``pos_Y``. They are kept as they are, so
    that a model that normalises positions per sequence reads their geometry
    (and one that does not can tell the unit, which is why none should read
    raw positions). In a demo measured in metres, a segment without depth
    (``pos_Z = 0``) takes the same track's nearest measured position in
    time, else the mean measured position of its keyframe, else the origin.
    """
    recorded = [n.position for k in keyframes for n in k.nodes if n.position is not None]
    if recorded and all(p[2] == 0 for p in recorded):
        return keyframes
    measured: dict[int, list[tuple[int, tuple[float, float, float]]]] = {}
    for k, keyframe in enumerate(keyframes):
        for node in keyframe.nodes:
            if node.position is not None and node.position[2] > 0:
                measured.setdefault(node.id, []).append((k, node.position))
    filled = []
    for k, keyframe in enumerate(keyframes):
        valid = [n.position for n in keyframe.nodes if n.position and n.position[2] > 0]
        mean = np.mean(valid, axis=0) if valid else np.zeros(3)
        fallback = (float(mean[0]), float(mean[1]), float(mean[2]))
        nodes = []
        for node in keyframe.nodes:
            position = node.position
            if position is not None and position[2] <= 0:
                track = measured.get(node.id)
                position = min(track, key=lambda m: abs(m[0] - k))[1] if track else fallback
            nodes.append(replace(node, position=position))
        filled.append(keyframe.model_copy(update={"nodes": nodes}))
    return filled


def load_demo(path: Path, split: str, action: str) -> LabelledSequence:
    """Read one ``GraphML.xml``; raise :class:`DatasetError` naming it if it is bad."""
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise DatasetError(path, "file not found") from None
    except (ET.ParseError, OSError) as error:
        raise DatasetError(path, f"cannot parse: {error}") from None

    try:
        return _demo_from_root(root, path, split, action)
    except ValidationError as error:
        raise DatasetError(path, f"not a valid scene graph: {error}") from None


def _demo_from_root(root: ET.Element, path: Path, split: str, action: str) -> LabelledSequence:
    classes: dict[int, str] = {}
    for obj in root.iter("Object"):
        name = obj.get("obj")
        if name is None:
            raise DatasetError(path, "<Object> without attribute 'obj'")
        if name != NULL_OBJECT and name not in OBJECT_LABELS:
            raise DatasetError(path, f"unknown object class {name!r}")
        classes[_int_attribute(obj, "id", path)] = name

    keyframes: list[Keyframe] = []
    keyframe_ids: list[int] = []
    for frame in root.iter("KeyFrame"):
        nodes = []
        for element in frame.iter("Node"):
            segment = _int_attribute(element, "id", path)
            if segment not in classes:
                raise DatasetError(path, f"segment {segment} is missing from <ReplaceObject>")
            if classes[segment] != NULL_OBJECT:
                nodes.append(
                    Node(id=segment, label=classes[segment], position=_position(element, path))
                )
        kept = {node.id for node in nodes}
        edges = []
        for element in frame.iter("Edge"):
            source = _int_attribute(element, "source", path)
            target = _int_attribute(element, "target", path)
            relation = element.get("relation", "")
            if relation not in RELATIONS:
                raise DatasetError(path, f"unknown relation {relation!r}")
            if source in kept and target in kept and source != target:
                edges.append(Edge(source=source, target=target, relation=RELATIONS[relation]))
        keyframes.append(Keyframe(nodes=nodes, edges=edges))
        keyframe_ids.append(_int_attribute(frame, "ID", path))
    if not keyframes:
        raise DatasetError(path, "no <KeyFrame> elements")
    return LabelledSequence(
        name=path.parent.name,
        split=split,
        sequence=Sequence(keyframes=_fill_positions(keyframes)),
        labels=(action,) * len(keyframes),
        keyframe_ids=tuple(keyframe_ids),
    )


def load_split(root: Path, split: str) -> list[LabelledSequence]:
    """Every demo of one split, ordered by action then demo number."""
    if split not in SPLITS:
        raise ValueError(f"unknown MANIAC split {split!r}; expected one of {SPLITS}")
    folder = root / split
    if not folder.is_dir():
        raise DatasetError(folder, "MANIAC split folder not found (is GNET_DATA_DIR right?)")
    demos = []
    for action_dir in sorted(folder.glob("*_SECs")):
        action = action_dir.name.removesuffix("_SECs").lower()
        if action not in ACTIONS:
            raise DatasetError(action_dir, f"unknown action {action!r}")
        for demo_dir in sorted(p for p in action_dir.iterdir() if p.is_dir()):
            demos.append(load_demo(demo_dir / "GraphML.xml", split, action))
    if not demos:
        raise DatasetError(folder, "no demos found")
    return demos


def load_maniac(root: Path) -> dict[str, list[LabelledSequence]]:
    """``{"training": [...], "validation": [...], "test": [...]}`` from ``root/maniac``."""
    return {split: load_split(root / "maniac", split) for split in SPLITS}
