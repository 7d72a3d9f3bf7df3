"""Dataset loaders against the real data in ``training.paths.data_dir()``, and their errors.

The real-data tests do not skip: without the data they fail, naming the folder.
"""

import shutil
from collections import Counter
from pathlib import Path

import pytest

from scene_graph import Edge, InputSpec, Keyframe, Node, Sequence, featurize_window
from training.data import DatasetError, LabelledSequence
from training.data.maniac import (
    ACTIONS,
    OBJECT_LABELS,
    SPLITS,
    load_demo,
    load_maniac,
    load_split,
    maniac_spec,
)
from training.data.msrc9 import CLASSES, NODE_LABELS, load_msrc9
from training.data.windows import make_windows
from training.paths import data_dir

MSRC_FILES = (
    "MSRC_9_A.txt",
    "MSRC_9_graph_indicator.txt",
    "MSRC_9_node_labels.txt",
    "MSRC_9_graph_labels.txt",
)


@pytest.fixture(scope="module")
def root() -> Path:
    path = data_dir()
    assert (path / "maniac").is_dir(), f"MANIAC data missing: {path / 'maniac'} (GNET_DATA_DIR?)"
    assert (path / "msrc_9").is_dir(), f"MSRC-9 data missing: {path / 'msrc_9'} (GNET_DATA_DIR?)"
    return path


@pytest.fixture(scope="module")
def maniac(root) -> dict[str, list[LabelledSequence]]:
    return load_maniac(root)


@pytest.fixture(scope="module")
def msrc9(root) -> list[LabelledSequence]:
    return load_msrc9(root)


def _all_demos(maniac) -> list[LabelledSequence]:
    return [demo for split in SPLITS for demo in maniac[split]]


# --- MANIAC on the real data -------------------------------------------------------------


def test_maniac_demo_counts_by_split(maniac):
    assert set(maniac) == set(SPLITS)
    assert {split: len(demos) for split, demos in maniac.items()} == {
        "training": 80,
        "validation": 24,
        "test": 16,
    }
    assert len(_all_demos(maniac)) == 120
    for split, demos in maniac.items():
        assert all(demo.split == split for demo in demos)


def test_maniac_actions_have_fifteen_demos_each(maniac):
    counts = Counter(demo.label for demo in _all_demos(maniac))
    assert counts == dict.fromkeys(ACTIONS, 15)
    per_split = {split: Counter(d.label for d in maniac[split]) for split in SPLITS}
    assert per_split["training"] == dict.fromkeys(ACTIONS, 10)
    assert per_split["validation"] == dict.fromkeys(ACTIONS, 3)
    assert per_split["test"] == dict.fromkeys(ACTIONS, 2)


def test_maniac_demo_numbers_follow_the_fixed_split(maniac):
    numbers = {
        split: sorted({int(demo.name.rsplit("_", 1)[1]) for demo in maniac[split]})
        for split in SPLITS
    }
    assert numbers == {
        "training": list(range(1, 11)),
        "validation": [11, 12, 13],
        "test": [14, 15],
    }


def test_maniac_keyframe_total(maniac):
    demos = _all_demos(maniac)
    assert sum(len(demo.sequence.keyframes) for demo in demos) == 2272
    lengths = [len(demo.sequence.keyframes) for demo in demos]
    assert min(lengths) == 4
    assert max(lengths) == 72
    for demo in demos:
        assert len(demo.labels) == len(demo.sequence.keyframes)
        assert len(demo.keyframe_ids) == len(demo.sequence.keyframes)
        assert set(demo.labels) == {demo.label}


def test_maniac_labels_in_vocabulary_and_no_null(maniac):
    labels = Counter(
        node.label
        for demo in _all_demos(maniac)
        for keyframe in demo.sequence.keyframes
        for node in keyframe.nodes
    )
    assert "null" not in labels
    assert set(labels) <= set(OBJECT_LABELS)
    assert labels["Hand"] > 0


def test_maniac_relations_are_touching_or_no_connection(maniac):
    relations = Counter(
        edge.relation
        for demo in _all_demos(maniac)
        for keyframe in demo.sequence.keyframes
        for edge in keyframe.edges
    )
    assert set(relations) == {"touching", "no_connection"}


def test_maniac_keyframes_have_nodes_and_featurize(maniac):
    spec = maniac_spec()
    for demo in _all_demos(maniac):
        for keyframe in demo.sequence.keyframes:
            assert 1 <= len(keyframe.nodes) <= 16, demo.name
        graph = featurize_window(demo.sequence.keyframes[: spec.window], spec)
        assert graph.num_nodes > 0


# --- MSRC-9 on the real data -------------------------------------------------------------


def test_msrc9_graph_and_class_counts(msrc9):
    assert len(msrc9) == 221
    counts = Counter(graph.label for graph in msrc9)
    assert sorted(counts.values()) == sorted([19, 30, 30, 30, 23, 30, 29, 30])
    assert set(counts) == set(CLASSES)
    # The loader names raw label i "class_i", so file order is class order.
    assert [counts[name] for name in CLASSES] == [19, 30, 30, 30, 23, 30, 29, 30]


def test_msrc9_nodes_and_edges(msrc9):
    keyframes = [graph.sequence.keyframes[0] for graph in msrc9]
    assert all(len(graph.sequence.keyframes) == 1 for graph in msrc9)
    sizes = [len(keyframe.nodes) for keyframe in keyframes]
    assert sum(sizes) == 8968
    assert min(sizes) == 25
    assert max(sizes) == 55
    assert {node.label for kf in keyframes for node in kf.nodes} <= set(NODE_LABELS)
    assert {edge.relation for kf in keyframes for edge in kf.edges} == {"adjacent"}
    # MSRC_9_A.txt lists each of its undirected edges both ways: 43,288 lines.
    assert sum(len(kf.edges) for kf in keyframes) == 43288 // 2
    names = [graph.name for graph in msrc9]
    assert names[0] == "msrc9_001"
    assert len(set(names)) == 221


# --- Errors, on files written in tmp_path ------------------------------------------------

GOOD_GRAPHML = """<?xml version='1.0' encoding='UTF-8'?>
<GraphML>
  <ReplaceObject>
    <Object id="3" obj="null"/>
    <Object id="4" obj="Cucumber"/>
    <Object id="13" obj="Hand"/>
  </ReplaceObject>
  <KeyFrame ID="10">
    <Node id="3"/><Node id="4"/><Node id="13"/>
    <Edge source="3" target="4" relation="Touching"/>
    <Edge source="4" target="13" relation="Touching"/>
  </KeyFrame>
  <KeyFrame ID="20">
    <Node id="4"/><Node id="13"/>
    <Edge source="13" target="4" relation="NoConnection"/>
  </KeyFrame>
</GraphML>
"""


def _write_demo(tmp_path: Path, text: str, split: str = "training") -> Path:
    path = tmp_path / "maniac" / split / "CHOPPING_SECs" / "Chopping_01" / "GraphML.xml"
    path.parent.mkdir(parents=True)
    path.write_text(text)
    return path


def test_good_tmp_demo_loads_dropping_null_segments(tmp_path):
    _write_demo(tmp_path, GOOD_GRAPHML)
    (demo,) = load_split(tmp_path / "maniac", "training")
    assert demo.name == "Chopping_01"
    assert demo.label == "chopping"
    assert demo.keyframe_ids == (10, 20)
    first, second = demo.sequence.keyframes
    assert first.nodes == [Node(id=4, label="Cucumber"), Node(id=13, label="Hand")]
    assert first.edges == [Edge(source=4, target=13, relation="touching")]
    assert second.edges == [Edge(source=13, target=4, relation="no_connection")]


def test_malformed_graphml_names_the_file(tmp_path):
    path = _write_demo(tmp_path, GOOD_GRAPHML[:200])  # cut off mid-document
    with pytest.raises(DatasetError) as caught:
        load_maniac(tmp_path)
    assert str(path) in str(caught.value)
    assert caught.value.path == path


@pytest.mark.parametrize(
    "text",
    [
        GOOD_GRAPHML.replace('obj="Hand"', 'obj="Toaster"'),
        GOOD_GRAPHML.replace('relation="Touching"', 'relation="Holding"', 1),
        GOOD_GRAPHML.replace('<Node id="13"/>', '<Node id="99"/>', 1),
        GOOD_GRAPHML.replace('<Node id="4"/>', '<Node id="four"/>', 1),
        GOOD_GRAPHML.replace('<KeyFrame ID="20">', "<KeyFrame>"),
        "<GraphML><ReplaceObject/></GraphML>",
    ],
    ids=["unknown-object", "unknown-relation", "unmapped-segment", "bad-int", "no-id", "empty"],
)
def test_invalid_graphml_content_names_the_file(tmp_path, text):
    path = _write_demo(tmp_path, text)
    with pytest.raises(DatasetError) as caught:
        load_split(tmp_path / "maniac", "training")
    assert str(path) in str(caught.value)


@pytest.mark.parametrize(
    "text",
    [
        GOOD_GRAPHML.replace('<Node id="4"/><Node id="13"/>', '<Node id="4"/><Node id="4"/>', 1),
        GOOD_GRAPHML.replace('id="13"', 'id="-13"'),
    ],
    ids=["duplicate-node-in-keyframe", "negative-segment-id"],
)
def test_graphml_the_schema_rejects_names_the_file(tmp_path, text):
    path = _write_demo(tmp_path, text)
    with pytest.raises(DatasetError) as caught:
        load_split(tmp_path / "maniac", "training")
    assert str(path) in str(caught.value)


def test_missing_graphml_names_the_file(tmp_path):
    path = tmp_path / "nowhere" / "GraphML.xml"
    with pytest.raises(DatasetError, match="file not found") as caught:
        load_demo(path, "training", "chopping")
    assert str(path) in str(caught.value)


def test_missing_split_folder_is_named(tmp_path):
    _write_demo(tmp_path, GOOD_GRAPHML, split="training")
    with pytest.raises(DatasetError) as caught:
        load_maniac(tmp_path)
    missing = tmp_path / "maniac" / "validation"
    assert caught.value.path == missing
    assert str(missing) in str(caught.value)


def test_missing_maniac_root_is_named(tmp_path):
    with pytest.raises(DatasetError) as caught:
        load_maniac(tmp_path)
    assert str(tmp_path / "maniac" / "training") in str(caught.value)


def test_unknown_split_name_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="unknown MANIAC split"):
        load_split(tmp_path, "train")


@pytest.mark.parametrize("missing", MSRC_FILES)
def test_missing_msrc9_file_is_named(root, tmp_path, missing):
    folder = tmp_path / "msrc_9"
    folder.mkdir()
    for name in MSRC_FILES:
        if name != missing:
            shutil.copy(root / "msrc_9" / name, folder / name)
    with pytest.raises(DatasetError, match="file not found") as caught:
        load_msrc9(tmp_path)
    assert caught.value.path == folder / missing
    assert str(folder / missing) in str(caught.value)


def test_malformed_msrc9_file_is_named(root, tmp_path):
    folder = tmp_path / "msrc_9"
    folder.mkdir()
    for name in MSRC_FILES:
        shutil.copy(root / "msrc_9" / name, folder / name)
    bad = folder / "MSRC_9_node_labels.txt"
    bad.write_text(bad.read_text().replace("\n", "\nx\n", 1))
    with pytest.raises(DatasetError) as caught:
        load_msrc9(tmp_path)
    assert str(bad) in str(caught.value)


# --- Windows -------------------------------------------------------------------------------


def test_maniac_training_windows(maniac):
    spec = maniac_spec()
    training = maniac["training"]
    windows = make_windows(training, spec, list(ACTIONS))
    expected = sum(max(1, len(d.sequence.keyframes) - spec.window + 1) for d in training)
    assert len(windows) == expected
    for window in windows:
        demo = training[window.sequence_index]
        assert window.recognition == ACTIONS.index(demo.label)
        assert window.prediction == window.recognition
        assert window.num_keyframes == len(demo.sequence.keyframes)
        assert window.stop - window.start == min(spec.window, window.num_keyframes)
    per_demo = Counter(window.sequence_index for window in windows)
    assert sorted(per_demo) == list(range(len(training)))


@pytest.fixture
def small_spec() -> InputSpec:
    return InputSpec(object_labels=["Hand", "Knife"], relations=["touching"], window=3)


def _stream(labels: str) -> LabelledSequence:
    keyframes = [Keyframe(nodes=[Node(id=1, label="Hand")]) for _ in labels]
    return LabelledSequence(
        name="stream",
        split="training",
        sequence=Sequence(keyframes=keyframes),
        labels=tuple(labels),
    )


def test_prediction_target_is_next_windows_recognition(small_spec):
    windows = make_windows([_stream("aaaabbb")], small_spec, ["a", "b"], horizon=1)
    assert [(w.start, w.stop) for w in windows] == [(0, 3), (1, 4), (2, 5), (3, 6), (4, 7)]
    recognition = [w.recognition for w in windows]
    prediction = [w.prediction for w in windows]
    assert recognition == [0, 0, 1, 1, 1]  # the label at each window's last keyframe
    assert prediction == [0, 1, 1, 1, 1]
    assert prediction[:-1] == recognition[1:]
    assert prediction[-1] == recognition[-1]  # the last window's label is carried


def test_prediction_with_longer_horizon_and_b_to_a(small_spec):
    windows = make_windows([_stream("bbbbaaa")], small_spec, ["a", "b"], horizon=2)
    assert [w.recognition for w in windows] == [1, 1, 0, 0, 0]
    assert [w.prediction for w in windows] == [0, 0, 0, 0, 0]
    windows = make_windows([_stream("bbbbaaa")], small_spec, ["a", "b"], horizon=0)
    assert [w.prediction for w in windows] == [w.recognition for w in windows]


def test_windows_never_cross_sequences(small_spec):
    windows = make_windows([_stream("aaaa"), _stream("bb")], small_spec, ["a", "b"])
    assert [(w.sequence_index, w.start, w.stop) for w in windows] == [
        (0, 0, 3),
        (0, 1, 4),
        (1, 0, 2),
    ]
    assert [w.prediction for w in windows] == [0, 0, 1]
    assert windows[-1].observed_fraction == 1.0
    assert windows[0].observed_fraction == 0.75


def test_negative_horizon_is_rejected(small_spec):
    with pytest.raises(ValueError, match="horizon"):
        make_windows([_stream("aaa")], small_spec, ["a"], horizon=-1)
