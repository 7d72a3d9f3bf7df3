"""GNet's layers and heads: shapes, the paper's equation, train/eval behaviour."""

from __future__ import annotations

import torch
from torch_geometric.nn import GraphConv

from training.model import GNet, GNetConfig, TypedGraphConv


def _graph(num_graphs: int = 3, nodes: int = 5, features: int = 6, types: int = 3):
    generator = torch.Generator().manual_seed(0)
    n = num_graphs * nodes
    x = torch.eye(features)[torch.randint(0, features, (n,), generator=generator)]
    edges = []
    for g in range(num_graphs):
        for i in range(nodes - 1):
            a, b = g * nodes + i, g * nodes + i + 1
            edges += [(a, b), (b, a)]
    edge_index = torch.tensor(edges).t()
    edge_type = torch.randint(0, types, (edge_index.size(1),), generator=generator)
    batch = torch.arange(num_graphs).repeat_interleave(nodes)
    return x, edge_index, edge_type, batch


def test_typed_conv_with_one_type_is_pyg_graphconv() -> None:
    x, edge_index, edge_type, _ = _graph()
    ours = TypedGraphConv(6, 4, num_edge_types=1, aggr="add")
    reference = GraphConv(6, 4, aggr="add")
    with torch.no_grad():
        reference.lin_rel.weight.copy_(ours.lin_rel.weight)
        reference.lin_rel.bias.copy_(ours.lin_rel.bias)
        reference.lin_root.weight.copy_(ours.lin_root.weight)
    torch.testing.assert_close(ours(x, edge_index, edge_type), reference(x, edge_index))


def test_typed_conv_keeps_edge_types_apart() -> None:
    x = torch.eye(2)
    edge_index = torch.tensor([[0], [1]])
    conv = TypedGraphConv(2, 3, num_edge_types=2)
    as_type0 = conv(x, edge_index, torch.tensor([0]))
    as_type1 = conv(x, edge_index, torch.tensor([1]))
    assert not torch.allclose(as_type0[1], as_type1[1])
    torch.testing.assert_close(as_type0[0], as_type1[0])  # node 0 receives nothing


def test_output_shapes_both_heads() -> None:
    x, edge_index, edge_type, batch = _graph()
    model = GNet(GNetConfig(6, 8, 8, num_edge_types=3)).eval()
    out = model(x, edge_index, edge_type, batch, 3)
    assert out.recognition.shape == (3, 8)
    assert out.prediction is not None and out.prediction.shape == (3, 8)
    assert out.embedding.shape == (3, 42)
    assert out.mu.shape == out.logstd.shape == (15, 42)
    torch.testing.assert_close(out.recognition.exp().sum(1), torch.ones(3))


def test_recognition_only_model_has_no_prediction_head() -> None:
    x, edge_index, edge_type, batch = _graph()
    model = GNet(GNetConfig(6, 5, 0, hidden_channels=(16, 8), latent_channels=4)).eval()
    out = model(x, edge_index, edge_type, batch, 3)
    assert out.prediction is None
    assert out.recognition.shape == (3, 5)


def test_inference_is_deterministic_and_training_samples() -> None:
    x, edge_index, edge_type, batch = _graph()
    model = GNet(GNetConfig(6, 4, 4, hidden_channels=(16, 8), latent_channels=4, dropout=0.5))
    model.eval()
    first = model(x, edge_index, edge_type, batch, 3)
    second = model(x, edge_index, edge_type, batch, 3)
    torch.testing.assert_close(first.recognition, second.recognition)
    assert first.prediction is not None and second.prediction is not None
    torch.testing.assert_close(first.prediction, second.prediction)
    model.train()
    torch.manual_seed(1)
    sampled = model(x, edge_index, edge_type, batch, 3)
    assert not torch.allclose(sampled.recognition, first.recognition)


def test_graph_in_a_batch_scores_as_alone() -> None:
    # Pooling is per graph: batching must not mix graphs.
    x, edge_index, edge_type, batch = _graph(num_graphs=2)
    model = GNet(GNetConfig(6, 4, 4, hidden_channels=(16, 8), latent_channels=4)).eval()
    out = model(x, edge_index, edge_type, batch, 2)
    alone = model(x[:5], edge_index[:, :8], edge_type[:8], batch[:5], 1)
    torch.testing.assert_close(out.recognition[:1], alone.recognition)
