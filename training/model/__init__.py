"""The GNet models and their layers (PyTorch Geometric)."""

from training.model.gnet import GNet, GNetConfig, GNetOutput
from training.model.temporal import TemporalConfig, TemporalGNet
from training.model.typed_graph_conv import TypedGraphConv

__all__ = ["GNet", "GNetConfig", "GNetOutput", "TemporalConfig", "TemporalGNet", "TypedGraphConv"]
