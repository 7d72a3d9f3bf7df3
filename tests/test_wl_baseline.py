"""The WL subtree kernel + SVM baseline on tiny hand-made graphs."""

from __future__ import annotations

import numpy as np
import pytest

from scene_graph import GraphArrays
from training.baselines import WLResult, to_grakel, wl_kernels, wl_svm

NUM_LABELS = 3


def make_graph(labels: list[int], edges: list[tuple[int, int]]) -> GraphArrays:
    """A single graph with symmetric edges, as the featurization writes them."""
    x = np.zeros((len(labels), NUM_LABELS), dtype=np.float32)
    x[np.arange(len(labels)), labels] = 1.0
    both = sorted({(s, t) for s, t in edges} | {(t, s) for s, t in edges})
    edge_index = np.array(both, dtype=np.int64).reshape(-1, 2).T.copy()
    return GraphArrays(
        x=x,
        edge_index=edge_index,
        edge_type=np.zeros(edge_index.shape[1], dtype=np.int64),
        graph_sizes=np.array([len(labels)], dtype=np.int64),
    )


def path(n: int) -> GraphArrays:
    """Class 0: a path of label-0 nodes with a label-1 node at each end."""
    labels = [1] + [0] * (n - 2) + [1]
    return make_graph(labels, [(i, i + 1) for i in range(n - 1)])


def star(n: int) -> GraphArrays:
    """Class 1: a label-2 hub joined to label-0 leaves, plus one isolated label-1 node."""
    labels = [2] + [0] * (n - 2) + [1]
    return make_graph(labels, [(0, i) for i in range(1, n - 1)])


def problem() -> tuple[list[GraphArrays], np.ndarray, list[GraphArrays], np.ndarray]:
    train = [path(n) for n in range(4, 10)] + [star(n) for n in range(4, 10)]
    train_y = np.array([0] * 6 + [1] * 6)
    test = [path(n) for n in (3, 11, 14)] + [star(n) for n in (3, 11, 14)]
    test_y = np.array([0] * 3 + [1] * 3)
    return train, train_y, test, test_y


def test_separable_problem_is_classified_perfectly() -> None:
    train, train_y, test, test_y = problem()
    result = wl_svm(train, train_y, test, seed=0)
    assert isinstance(result, WLResult)
    np.testing.assert_array_equal(result.predicted, test_y)
    assert result.iterations in (1, 2, 3, 4, 5)
    assert result.C in (0.01, 0.1, 1.0, 10.0, 100.0)


def test_deterministic_for_a_seed() -> None:
    train, train_y, test, _ = problem()
    first = wl_svm(train, train_y, test, seed=3)
    second = wl_svm(train, train_y, test, seed=3)
    np.testing.assert_array_equal(first.predicted, second.predicted)
    assert (first.iterations, first.C) == (second.iterations, second.C)


def test_string_labels_and_a_class_too_small_for_the_folds() -> None:
    train, _, test, test_y = problem()
    # 9 paths, 3 stars: the inner CV must fall back to 3 stratified folds.
    train = train[:6] + [path(n) for n in (10, 12, 13)] + train[6:9]
    train_y = np.array(["path"] * 9 + ["star"] * 3)
    result = wl_svm(train, train_y, test, seed=0, inner_folds=5)
    expected = np.where(test_y == 0, "path", "star")
    np.testing.assert_array_equal(result.predicted, expected)


def test_edgeless_graphs_are_accepted() -> None:
    empty = make_graph([0, 1, 1], [])
    assert empty.num_edges == 0
    converted = to_grakel(empty)
    assert converted.get_labels(purpose="dictionary") == {0: 0, 1: 1, 2: 1}

    single = make_graph([2], [])
    k_train, k_test = wl_kernels([to_grakel(empty), to_grakel(path(4))], [to_grakel(single)], 2)
    assert k_train.shape == (2, 2) and k_test.shape == (1, 2)
    np.testing.assert_allclose(np.diag(k_train), 1.0)
    assert np.all(np.isfinite(k_test))

    train = [make_graph([0] * n, []) for n in (1, 2, 3)] + [path(n) for n in (4, 5, 6)]
    train_y = np.array([0, 0, 0, 1, 1, 1])
    result = wl_svm(train, train_y, [make_graph([0, 0], []), path(7)], seed=0)
    np.testing.assert_array_equal(result.predicted, [0, 1])


def test_isolated_nodes_are_kept() -> None:
    converted = to_grakel(star(5))  # node 4 has no edges
    assert converted.get_labels(purpose="dictionary") == {0: 2, 1: 0, 2: 0, 3: 0, 4: 1}
    # GraKeL keeps no edge entry for node 4, but WL still counts its label at
    # every iteration: with it, a graph is no longer identical to one without it.
    pair = make_graph([0, 0], [(0, 1)])
    pair_plus_isolated = make_graph([0, 0, 1], [(0, 1)])
    for h in (1, 3):
        k_train, k_test = wl_kernels([to_grakel(pair)], [to_grakel(pair_plus_isolated)], h)
        assert k_train[0, 0] == pytest.approx(1.0)
        # unnormalized: <[2,0],[2,1]> per level over sqrt(4 * 5) per level
        assert k_test[0, 0] == pytest.approx(2 / np.sqrt(5))


def test_a_batch_is_rejected() -> None:
    graph = path(4)
    batch = GraphArrays(graph.x, graph.edge_index, graph.edge_type, np.array([2, 2]))
    with pytest.raises(ValueError, match="single graph"):
        to_grakel(batch)
