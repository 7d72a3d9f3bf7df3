"""Weisfeiler-Lehman subtree kernel + SVM, the standard graph-kernel baseline.

Each graph is read from its :class:`~scene_graph.GraphArrays`: a node's label is
the argmax of its one-hot class row, and the edges, already symmetric, are read
as an undirected adjacency. Edge types are dropped: the vertex-histogram WL
kernel only relabels nodes, so spatial and temporal edges count alike.

:class:`WLClassifier` (``fit``, then ``predict``; :func:`wl_svm` both in one call)
chooses the WL iteration count ``h`` and the SVM's ``C`` by
stratified cross-validation on the training graphs alone, refits on all of them
and predicts the test graphs. The kernel is fitted once per ``h`` on the
training graphs and the test graphs are transformed against it; the inner folds
slice that one training matrix. That is exact, not a shortcut: with a
normalized WL subtree kernel the value for a pair of graphs does not depend on
the other graphs in the set (GraKeL's relabelling only renames the labels).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from grakel import Graph
from grakel.kernels import VertexHistogram, WeisfeilerLehman
from sklearn.model_selection import KFold, StratifiedKFold
from sklearn.svm import SVC

from scene_graph import GraphArrays

DEFAULT_ITERATIONS = (1, 2, 3, 4, 5)
DEFAULT_C = (0.01, 0.1, 1.0, 10.0, 100.0)


def to_grakel(graph: GraphArrays) -> Graph:
    """One featurized graph as a GraKeL graph: dict adjacency, isolated nodes included."""
    if graph.num_graphs != 1:
        raise ValueError(f"expected a single graph, got a batch of {graph.num_graphs}")
    if graph.num_nodes == 0:
        raise ValueError("a graph needs at least one node")
    labels = np.argmax(graph.x, axis=1)
    neighbours: dict[int, set[int]] = {i: set() for i in range(graph.num_nodes)}
    for source, target in graph.edge_index.T.tolist():
        neighbours[source].add(target)
        neighbours[target].add(source)
    adjacency = {node: sorted(others) for node, others in neighbours.items()}
    node_labels = {i: int(label) for i, label in enumerate(labels.tolist())}
    return Graph(adjacency, node_labels=node_labels, graph_format="dictionary")


def wl_kernels(
    train: Sequence[Graph], test: Sequence[Graph], iterations: int
) -> tuple[np.ndarray, np.ndarray]:
    """Normalized WL subtree kernels ``(K_train [n, n], K_test [m, n])`` after ``iterations``."""
    kernel = WeisfeilerLehman(n_iter=iterations, base_graph_kernel=VertexHistogram, normalize=True)
    k_train = np.asarray(kernel.fit_transform(list(train)), dtype=np.float64)
    k_test = (
        np.asarray(kernel.transform(list(test)), dtype=np.float64)
        if len(test)
        else np.zeros((0, len(train)), dtype=np.float64)
    )
    return k_train, k_test


@dataclass(frozen=True)
class WLResult:
    """Test predictions and the hyperparameters the inner cross-validation chose."""

    predicted: np.ndarray  # [num_test], labels drawn from train_y
    iterations: int  # WL iterations h
    C: float  # SVM regularization


def _fit_predict(
    k_train: np.ndarray, y: np.ndarray, k_test: np.ndarray, c: float, seed: int
) -> np.ndarray:
    classes = np.unique(y)
    if len(classes) == 1:  # SVC needs two classes; one class predicts itself
        return np.full(k_test.shape[0], classes[0], dtype=y.dtype)
    svm = SVC(kernel="precomputed", C=c, random_state=seed)
    svm.fit(k_train, y)
    return np.asarray(svm.predict(k_test)) if k_test.shape[0] else y[:0].copy()


def _inner_splits(y: np.ndarray, folds: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Stratified folds, as many as the smallest class allows (plain k-fold if it has one)."""
    _, counts = np.unique(y, return_counts=True)
    smallest = int(counts.min())
    if smallest >= 2:
        splitter: StratifiedKFold | KFold = StratifiedKFold(
            n_splits=min(folds, smallest), shuffle=True, random_state=seed
        )
    else:
        splitter = KFold(n_splits=min(folds, len(y)), shuffle=True, random_state=seed)
    return list(splitter.split(np.zeros(len(y)), y))


@dataclass
class WLClassifier:
    """The WL subtree kernel + SVM in scikit-learn's shape: the grids are its parameters,
    :meth:`fit` chooses ``h`` and ``C`` by inner CV on the training graphs and refits on all
    of them, :meth:`predict` answers other graphs. Nothing is fitted before :meth:`fit`.

    Inner accuracy is pooled over the folds; ties go to the smaller ``h``, then the smaller
    ``C`` (the grids are sorted first), so a fit is deterministic for a given ``seed``, which
    also seeds the inner folds.
    """

    seed: int = 0
    iterations_grid: Sequence[int] = DEFAULT_ITERATIONS
    C_grid: Sequence[float] = DEFAULT_C
    inner_folds: int = 5

    def fit(self, train: Sequence[GraphArrays], train_y: np.ndarray) -> WLClassifier:
        y = np.asarray(train_y)
        if y.ndim != 1 or len(y) != len(train):
            raise ValueError(f"train_y must be 1-D with one label per graph, got shape {y.shape}")
        if len(train) < 2:
            raise ValueError("need at least two training graphs")
        if not self.iterations_grid or not self.C_grid:
            raise ValueError("the iteration and C grids must not be empty")
        if self.inner_folds < 2:
            raise ValueError(f"inner_folds must be ≥ 2, got {self.inner_folds}")
        iterations_grid = sorted(set(self.iterations_grid))
        c_grid = sorted(set(self.C_grid))
        graphs = [to_grakel(g) for g in train]
        search = len(iterations_grid) * len(c_grid) > 1
        splits = _inner_splits(y, self.inner_folds, self.seed) if search else []
        best: tuple[float, int, float] | None = None  # (inner accuracy, h, C)
        for h in iterations_grid:
            k_train, _ = wl_kernels(graphs, [], h)
            for c in c_grid:
                accuracy = 0.0
                if search:
                    correct = 0
                    for fit_idx, held_idx in splits:
                        predicted = _fit_predict(
                            k_train[np.ix_(fit_idx, fit_idx)],
                            y[fit_idx],
                            k_train[np.ix_(held_idx, fit_idx)],
                            c,
                            self.seed,
                        )
                        correct += int(np.sum(predicted == y[held_idx]))
                    accuracy = correct / len(y)
                if best is None or accuracy > best[0]:
                    best = (accuracy, h, c)
        assert best is not None
        self.iterations_, self.C_ = best[1], float(best[2])
        # The chosen kernel, fitted on every training graph: what test graphs are read by.
        self.kernel_ = WeisfeilerLehman(
            n_iter=self.iterations_, base_graph_kernel=VertexHistogram, normalize=True
        )
        k_train = np.asarray(self.kernel_.fit_transform(graphs), dtype=np.float64)
        self.y_ = y
        self.svm_: SVC | None = None
        if len(np.unique(y)) > 1:  # SVC needs two classes; one class predicts itself
            self.svm_ = SVC(kernel="precomputed", C=self.C_, random_state=self.seed)
            self.svm_.fit(k_train, y)
        return self

    def predict(self, graphs: Sequence[GraphArrays]) -> np.ndarray:
        if not graphs:
            return self.y_[:0].copy()
        if self.svm_ is None:
            return np.full(len(graphs), self.y_[0], dtype=self.y_.dtype)
        k = np.asarray(self.kernel_.transform([to_grakel(g) for g in graphs]), dtype=np.float64)
        return np.asarray(self.svm_.predict(k))


def wl_svm(
    train: Sequence[GraphArrays],
    train_y: np.ndarray,
    test: Sequence[GraphArrays],
    seed: int,
    iterations_grid: Sequence[int] = DEFAULT_ITERATIONS,
    C_grid: Sequence[float] = DEFAULT_C,
    inner_folds: int = 5,
) -> WLResult:
    """Fit a :class:`WLClassifier` on ``train`` and predict ``test``, in one call."""
    model = WLClassifier(seed, iterations_grid, C_grid, inner_folds).fit(train, train_y)
    return WLResult(predicted=model.predict(test), iterations=model.iterations_, C=model.C_)
