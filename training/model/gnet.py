"""GNet: a variational graph autoencoder with a recognition and a prediction head."""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, field
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.nn import Set2Set, global_mean_pool

from training.model.typed_graph_conv import TypedGraphConv


@dataclass(frozen=True)
class GNetConfig:
    """Every size and switch of the network; stored with each trained model.

    The defaults are the paper's MANIAC network as its published code builds
    it (first layer 672 wide, latent 42, Set2Set over 8 channels with 12 steps
    and 12 LSTM layers). ``num_prediction_classes = 0`` drops the prediction
    head (the paper's recognition-only runs, MSRC-9).
    """

    in_channels: int
    num_recognition_classes: int
    num_prediction_classes: int
    num_edge_types: int = 1
    hidden_channels: tuple[int, ...] = (672, 336)
    latent_channels: int = 42
    aggr: str = "add"
    prediction_channels: int = 8
    set2set_steps: int = 12
    set2set_layers: int = 12
    prediction_hidden: int = 16
    dropout: float = 0.5
    variational: bool = True
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GNetConfig:
        data = dict(data)
        data["hidden_channels"] = tuple(data["hidden_channels"])
        return cls(**data)


class GNetOutput(NamedTuple):
    recognition: Tensor  # [B, C_R] log-probabilities
    prediction: Tensor | None  # [B, C_P] log-probabilities, or None without the head
    embedding: Tensor  # [B, latent] graph embedding: mean of μ over each graph's nodes
    mu: Tensor  # [N, latent]
    logstd: Tensor  # [N, latent]


class GNet(nn.Module):
    r"""GNet from Akyol, Sariel and Aksoy, "A Variational Graph Autoencoder for
    Manipulation Action Recognition and Prediction" (ICAR 2021).

    **Encoder** (VGAE, Kipf & Welling 2016): three GraphConv layers (Morris et
    al. 2019, :class:`TypedGraphConv`) with ReLUs after the first two; the third
    is a pair of convolutions giving :math:`\mu` and :math:`\log\sigma`, and

    .. math::
        \mathbf{Z} = \mu + \sigma \odot \epsilon,\quad \epsilon \sim \mathcal{N}(0, I)

    while training (:math:`\mathbf{Z} = \mu` in evaluation).

    **Recognition head**: :math:`\log\mathrm{softmax}(W_R \cdot
    \mathrm{mean}_{i \in G} \mathbf{z}_i)`.

    **Prediction head**: GraphConv, then Set2Set (Vinyals et al. 2016),

    .. math::
        \mathbf{q}_t = \mathrm{LSTM}(\mathbf{q}^*_{t-1}),\quad
        \alpha_{i,t} = \mathrm{softmax}_i(\mathbf{v}_i \cdot \mathbf{q}_t),\quad
        \mathbf{r}_t = \textstyle\sum_i \alpha_{i,t}\mathbf{v}_i,\quad
        \mathbf{q}^*_t = \mathbf{q}_t \,\Vert\, \mathbf{r}_t ,

    then Linear → ReLU → dropout → Linear → log-softmax.

    The loss (paper eq. 3) is :math:`\mathcal{L} = \mathcal{L}_R + \mathcal{L}_P`,
    both negative log-likelihoods; :func:`kl_divergence` gives the optional VGAE
    term. Unlike the published code, dropout is off at inference and no edge is
    dropped at test time.
    """

    def __init__(self, config: GNetConfig) -> None:
        super().__init__()
        self.config = config
        widths = (config.in_channels, *config.hidden_channels)
        self.convs = nn.ModuleList(
            TypedGraphConv(w_in, w_out, config.num_edge_types, config.aggr)
            for w_in, w_out in itertools.pairwise(widths)
        )
        last = widths[-1]
        self.conv_mu = TypedGraphConv(
            last, config.latent_channels, config.num_edge_types, config.aggr
        )
        self.conv_logstd = TypedGraphConv(
            last, config.latent_channels, config.num_edge_types, config.aggr
        )
        self.recognition_head = nn.Linear(config.latent_channels, config.num_recognition_classes)
        self.prediction_conv: TypedGraphConv | None = None
        if config.num_prediction_classes:
            self.prediction_conv = TypedGraphConv(
                config.latent_channels, config.prediction_channels, config.num_edge_types, "add"
            )
            self.set2set = Set2Set(
                config.prediction_channels,
                processing_steps=config.set2set_steps,
                num_layers=config.set2set_layers,
            )
            self.prediction_hidden = nn.Linear(
                2 * config.prediction_channels, config.prediction_hidden
            )
            self.prediction_head = nn.Linear(
                config.prediction_hidden, config.num_prediction_classes
            )

    def encode(self, x: Tensor, edge_index: Tensor, edge_type: Tensor) -> tuple[Tensor, Tensor]:
        """:math:`\\mu` and :math:`\\log\\sigma` of every node."""
        for conv in self.convs:
            x = conv(x, edge_index, edge_type).relu()
        return self.conv_mu(x, edge_index, edge_type), self.conv_logstd(x, edge_index, edge_type)

    def forward(
        self, x: Tensor, edge_index: Tensor, edge_type: Tensor, batch: Tensor, num_graphs: int
    ) -> GNetOutput:
        mu, logstd = self.encode(x, edge_index, edge_type)
        if self.training and self.config.variational:
            # Clamped as in PyG's VGAE, so exp() cannot overflow early in training.
            z = mu + torch.randn_like(mu) * torch.exp(logstd.clamp(max=10.0))
        else:
            z = mu
        recognition = F.log_softmax(
            self.recognition_head(global_mean_pool(z, batch, num_graphs)), dim=-1
        )
        prediction = None
        if self.prediction_conv is not None:
            h = self.prediction_conv(z, edge_index, edge_type)
            h = self.set2set(h, batch, dim_size=num_graphs)
            h = F.dropout(self.prediction_hidden(h).relu(), self.config.dropout, self.training)
            prediction = F.log_softmax(self.prediction_head(h), dim=-1)
        embedding = global_mean_pool(mu, batch, num_graphs)
        return GNetOutput(recognition, prediction, embedding, mu, logstd)


def kl_divergence(mu: Tensor, logstd: Tensor) -> Tensor:
    """The VGAE's KL term, averaged over nodes (as PyG's ``VGAE.kl_loss``)."""
    logstd = logstd.clamp(max=10.0)
    return -0.5 * torch.mean(torch.sum(1 + 2 * logstd - mu**2 - logstd.exp() ** 2, dim=1))
