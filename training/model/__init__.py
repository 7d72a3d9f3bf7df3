"""The GNet model and its layers (PyTorch Geometric)."""

from training.model.gnet import GNet, GNetConfig, GNetOutput
from training.model.typed_graph_conv import TypedGraphConv

__all__ = ["GNet", "GNetConfig", "GNetOutput", "TypedGraphConv"]
