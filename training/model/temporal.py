"""TemporalGNet: GNet's window encoder read keyframe by keyframe by a recurrent state."""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from training.model.typed_graph_conv import TypedGraphConv


@dataclass(frozen=True)
class TemporalConfig:
    """Every size and switch of the temporal network; stored with each trained model.

    The state a sequence carries between keyframes is ``[h ‖ m]`` per member: the
    GRU's hidden vector (``recurrent_channels``) and the running maximum of the
    window embeddings (``embedding_channels``), so ``state_size`` is
    ``members × (recurrent_channels + embedding_channels)``.
    """

    in_channels: int
    num_recognition_classes: int
    num_prediction_classes: int
    num_edge_types: int = 1
    hidden_channels: tuple[int, ...] = (64, 64)
    embedding_channels: int = 64
    recurrent_channels: int = 64
    head_hidden: int = 64
    dropout: float = 0.2
    members: int = 1  # an ensemble of this many independently initialised networks
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def member_state_size(self) -> int:
        return self.recurrent_channels + self.embedding_channels

    @property
    def state_size(self) -> int:
        return self.members * self.member_state_size

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TemporalConfig:
        data = dict(data)
        data["hidden_channels"] = tuple(data["hidden_channels"])
        return cls(**data)


class TemporalMember(nn.Module):
    r"""One network of :class:`TemporalGNet`: GNet's encoder over each keyframe's
    window, a GRU and a running maximum over the window embeddings, and both heads
    after every keyframe.

    **Window encoder** (from GNet, Akyol, Sariel and Aksoy, ICAR 2021): the graph
    :math:`G_t` of the newest window (keyframes :math:`\max(0, t-W+1) … t`,
    featurized exactly as GNet's windows) goes through typed GraphConv layers
    (Morris et al., AAAI 2019; :class:`TypedGraphConv`), ReLU after each, and is
    pooled to one vector by mean and sum over its nodes:

    .. math::
        \mathbf{e}_t = \mathrm{ReLU}\big(W_e\,[\mathrm{mean}_{i \in G_t}\mathbf{h}_i
                       \,\Vert\, \textstyle\sum_{i \in G_t}\mathbf{h}_i] + b_e\big).

    **Sequence state** (beyond the paper; the recurrence of Cho et al. 2014):

    .. math::
        \mathbf{h}_t = \mathrm{GRU}(\mathbf{e}_t, \mathbf{h}_{t-1}),\qquad
        \mathbf{m}_t = \max(\mathbf{m}_{t-1}, \mathbf{e}_t),\qquad
        \mathbf{h}_{-1} = \mathbf{m}_{-1} = \mathbf{0}.

    :math:`\mathbf{m}_t` is an order-free memory of every window seen so far — a
    learned bag of the contact events of the prefix, the information a semantic
    event chain (Aksoy et al., IJRR 2011) keeps; since :math:`\mathbf{e}_t \ge 0`
    the zero state is its identity. The GRU adds their order.

    **Heads**, for :math:`k \in \{R, P\}` (recognition, prediction):

    .. math::
        \log p_k(\cdot \mid G_{0..t}) = \log\mathrm{softmax}\big(W_k^{(2)}\,
            \mathrm{ReLU}(W_k^{(1)} [\mathbf{h}_t \Vert \mathbf{m}_t] + b_k^{(1)}) + b_k^{(2)}\big).

    Its state is ``[h_t ‖ m_t]`` (:attr:`TemporalConfig.member_state_size`).
    """

    def __init__(self, config: TemporalConfig) -> None:
        super().__init__()
        self.config = config
        widths = (config.in_channels, *config.hidden_channels)
        self.convs = nn.ModuleList(
            TypedGraphConv(w_in, w_out, config.num_edge_types, "add")
            for w_in, w_out in itertools.pairwise(widths)
        )
        self.embed = nn.Linear(2 * widths[-1], config.embedding_channels)
        self.gru = nn.GRUCell(config.embedding_channels, config.recurrent_channels)
        features = config.member_state_size
        self.recognition_head = nn.Sequential(
            nn.Linear(features, config.head_hidden),
            nn.ReLU(),
            nn.Dropout(config.dropout),
            nn.Linear(config.head_hidden, config.num_recognition_classes),
        )
        self.prediction_head = nn.Sequential(
            nn.Linear(features, config.head_hidden),
            nn.ReLU(),
            nn.Dropout(config.dropout),
            nn.Linear(config.head_hidden, max(1, config.num_prediction_classes)),
        )

    def embed_windows(
        self, x: Tensor, edge_index: Tensor, edge_type: Tensor, graph_sizes: Tensor
    ) -> Tensor:
        """:math:`\\mathbf{e}` of each of the ``len(graph_sizes)`` window graphs, [B, D]."""
        for conv in self.convs:
            x = conv(x, edge_index, edge_type).relu()
        num_graphs = graph_sizes.shape[0]
        batch = torch.repeat_interleave(torch.arange(num_graphs), graph_sizes)
        total = torch.zeros(num_graphs, x.shape[1], dtype=x.dtype).index_add(0, batch, x)
        mean = total / graph_sizes.clamp(min=1).unsqueeze(1).to(x.dtype)
        embedding: Tensor = self.embed(torch.cat([mean, total], dim=1)).relu()
        return embedding

    def _advance(self, embedding: Tensor, state: Tensor) -> Tensor:
        """``[h_t ‖ m_t]`` from :math:`\\mathbf{e}_t` and ``[h_{t-1} ‖ m_{t-1}]``."""
        r = self.config.recurrent_channels
        hidden = self.gru(embedding, state[:, :r])
        memory = torch.maximum(state[:, r:], embedding)
        return torch.cat([hidden, memory], dim=1)

    def _heads(self, state: Tensor) -> tuple[Tensor, Tensor]:
        return (
            F.log_softmax(self.recognition_head(state), dim=-1),
            F.log_softmax(self.prediction_head(state), dim=-1),
        )

    def step(
        self, x: Tensor, edge_index: Tensor, edge_type: Tensor, graph_sizes: Tensor, state: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """One keyframe for each of B sequences: their newest windows and states in,
        ``(recognition_logp [B, Cr], prediction_logp [B, Cp], new_state [B, S])`` out."""
        new_state = self._advance(self.embed_windows(x, edge_index, edge_type, graph_sizes), state)
        recognition, prediction = self._heads(new_state)
        return recognition, prediction, new_state

    def forward_sequences(
        self,
        x: Tensor,
        edge_index: Tensor,
        edge_type: Tensor,
        graph_sizes: Tensor,
        lengths: Tensor,
    ) -> tuple[Tensor, Tensor]:
        """Every keyframe of several whole sequences at once.

        The window graphs are laid out sequence by sequence, oldest first, and
        ``lengths[b]`` is the keyframe count of sequence ``b``. Returns both heads'
        log-probabilities at every keyframe, [sum(lengths), C], in that order.
        """
        embedding = self.embed_windows(x, edge_index, edge_type, graph_sizes)
        longest = int(lengths.max())
        starts = torch.cumsum(lengths, 0) - lengths
        # Row (b, t) of the padded layout is window starts[b] + t; padding reads
        # row 0 and is discarded (it only ever follows a sequence's last step).
        position = torch.arange(longest).unsqueeze(0)
        valid = position < lengths.unsqueeze(1)
        rows = torch.where(valid, starts.unsqueeze(1) + position, torch.zeros_like(position))
        padded = embedding[rows]  # [B, T, D]
        # The GRUCell's own weights through the fused sequence kernel: the same
        # equations as folding the cell, without a Python loop over keyframes.
        cell = self.gru
        start = torch.zeros(1, lengths.shape[0], self.config.recurrent_channels)
        weights = [cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh]
        hidden, _ = torch.gru(padded, start, weights, True, 1, 0.0, self.training, False, True)
        memory = torch.cummax(padded, dim=1).values  # max with the zero state: e ≥ 0
        stacked = torch.cat([hidden, memory], dim=2)[valid]  # [sum(lengths), S], sequence-major
        return self._heads(stacked)


class TemporalGNet(nn.Module):
    r"""The temporal GNet: :class:`TemporalMember` networks read a sequence keyframe by
    keyframe and, after every keyframe, give both heads' probabilities.

    With ``members = M`` (an ensemble, Lakshminarayanan et al. 2017) the members are
    initialised and trained independently (each its own loss) and their
    probabilities are averaged, :math:`p_k = \frac{1}{M}\sum_m p_k^{(m)}`; the
    state is the members' states side by side. The output after keyframe ``t``
    uses keyframes ``≤ t`` only; dropout is off in evaluation, so inference is
    deterministic; the zero state is the initial one. Training runs
    :meth:`member_sequences` on whole demos (a loss at every keyframe); folding
    :meth:`step` over a demo gives the same outputs as :meth:`forward_sequences`.
    """

    def __init__(self, config: TemporalConfig) -> None:
        super().__init__()
        self.config = config
        self.members: list[TemporalMember] = nn.ModuleList(  # type: ignore[assignment]
            TemporalMember(config) for _ in range(config.members)
        )

    def initial_state(self, batch_size: int) -> Tensor:
        return torch.zeros(batch_size, self.config.state_size)

    def embed_windows(
        self, x: Tensor, edge_index: Tensor, edge_type: Tensor, graph_sizes: Tensor
    ) -> Tensor:
        r"""The first member's window embedding :math:`\mathbf{e}`, [B, embedding_channels]."""
        embedding: Tensor = self.members[0].embed_windows(x, edge_index, edge_type, graph_sizes)
        return embedding

    @staticmethod
    def _average(log_probs: list[Tensor]) -> Tensor:
        if len(log_probs) == 1:
            return log_probs[0]
        return torch.logsumexp(torch.stack(log_probs), dim=0) - math.log(len(log_probs))

    def step(
        self, x: Tensor, edge_index: Tensor, edge_type: Tensor, graph_sizes: Tensor, state: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """One keyframe for each of B sequences: their newest windows and states in,
        ``(recognition_logp [B, Cr], prediction_logp [B, Cp], new_state [B, S])`` out."""
        size = self.config.member_state_size
        outputs = [
            member.step(x, edge_index, edge_type, graph_sizes, state[:, m * size : (m + 1) * size])
            for m, member in enumerate(self.members)
        ]
        return (
            self._average([o[0] for o in outputs]),
            self._average([o[1] for o in outputs]),
            torch.cat([o[2] for o in outputs], dim=1),
        )

    def member_sequences(
        self,
        x: Tensor,
        edge_index: Tensor,
        edge_type: Tensor,
        graph_sizes: Tensor,
        lengths: Tensor,
    ) -> list[tuple[Tensor, Tensor]]:
        """Each member's :meth:`TemporalMember.forward_sequences` (for training)."""
        return [
            member.forward_sequences(x, edge_index, edge_type, graph_sizes, lengths)
            for member in self.members
        ]

    def forward_sequences(
        self,
        x: Tensor,
        edge_index: Tensor,
        edge_type: Tensor,
        graph_sizes: Tensor,
        lengths: Tensor,
    ) -> tuple[Tensor, Tensor]:
        """Every keyframe of several whole sequences at once (see
        :meth:`TemporalMember.forward_sequences`): the ensemble's log-probabilities."""
        outputs = self.member_sequences(x, edge_index, edge_type, graph_sizes, lengths)
        return self._average([o[0] for o in outputs]), self._average([o[1] for o in outputs])
