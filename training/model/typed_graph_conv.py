"""GraphConv with one neighbour weight per edge type."""

from __future__ import annotations

from torch import Tensor, nn
from torch_geometric.utils import scatter


class TypedGraphConv(nn.Module):
    r"""The graph convolution of Morris et al., "Weisfeiler and Leman Go Neural:
    Higher-order Graph Neural Networks" (AAAI 2019), with relation types.

    The paper's layer (GNet, eq. 1) is

    .. math::
        \mathbf{x}_i' = \Theta_1 \mathbf{x}_i
                      + \Theta_2 \sum_{j \in \mathcal{N}(i)} e_{j,i} \, \mathbf{x}_j .

    With ``num_edge_types = T > 1`` each type ``t`` gets its own
    :math:`\Theta_2^{(t)}`, so a *touching* neighbour and the same object one
    keyframe earlier are told apart:

    .. math::
        \mathbf{x}_i' = \Theta_1 \mathbf{x}_i
                      + \sum_{t=1}^{T} \Theta_2^{(t)} \operatorname{aggr}_{j \in \mathcal{N}_t(i)}
                        \mathbf{x}_j .

    It is computed as one scatter into ``N·T`` rows and one linear map of the
    ``[N, T·F]`` result, which equals the sum above. With ``T = 1`` and
    ``aggr="add"`` it is exactly :class:`torch_geometric.nn.GraphConv`.
    """

    def __init__(
        self, in_channels: int, out_channels: int, num_edge_types: int = 1, aggr: str = "add"
    ) -> None:
        super().__init__()
        if aggr not in ("add", "mean"):
            raise ValueError(f"aggr must be 'add' or 'mean', got {aggr!r}")
        self.in_channels = in_channels
        self.out_channels = out_channels
        self.num_edge_types = num_edge_types
        self.aggr = aggr
        self.lin_rel = nn.Linear(in_channels * num_edge_types, out_channels)
        self.lin_root = nn.Linear(in_channels, out_channels, bias=False)

    def forward(self, x: Tensor, edge_index: Tensor, edge_type: Tensor) -> Tensor:
        num_nodes = x.size(0)
        source, target = edge_index[0], edge_index[1]
        types = self.num_edge_types
        slot = target if types == 1 else target * types + edge_type
        reduce = "sum" if self.aggr == "add" else "mean"
        aggregated = scatter(
            x.index_select(0, source),
            slot,
            dim=0,
            dim_size=num_nodes * self.num_edge_types,
            reduce=reduce,
        )
        aggregated = aggregated.reshape(num_nodes, self.num_edge_types * self.in_channels)
        out: Tensor = self.lin_rel(aggregated) + self.lin_root(x)
        return out

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.in_channels}, {self.out_channels}, "
            f"num_edge_types={self.num_edge_types}, aggr={self.aggr!r})"
        )
