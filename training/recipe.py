"""Training recipes: the paper's settings, and the default this project measured best.

A recipe is everything about a run except the data and the seed. ``paper``
reproduces the published protocol (Adam at 1e-6, batch 1, the published
layer sizes, 200 epochs on MANIAC and 500 on MSRC-9). ``default`` is the
recipe chosen by the measurements in the README's training section.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

DATASETS = ("maniac", "msrc9")
PRESETS = ("default", "paper")


@dataclass(frozen=True)
class Recipe:
    epochs: int
    batch_size: int
    lr: float
    weight_decay: float = 0.0
    kl_weight: float = 0.0  # weight of the VGAE KL term; 0 leaves it out, as the paper does
    typed_edges: bool = True  # one GraphConv weight per relation type (else all edges alike)
    temporal_edges: bool = True
    position_features: bool = False  # one-hot keyframe slot appended to node features
    relation_changes: bool = False  # typed edges where a relation starts or ends
    weighting: str = "none"  # per-window loss weights: none, class or demo (see train.py)
    edge_dropout: float = 0.0  # share of edges hidden in each training batch (augmentation)
    horizon: int = 1  # the prediction head's target: the window this many steps ahead
    lr_schedule: str = "constant"  # or "cosine"
    ema_decay: float = 0.0  # > 0: score and keep a moving average of the weights (per step)
    model: dict[str, Any] = field(default_factory=dict)  # GNetConfig overrides

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def with_overrides(self, **changes: Any) -> Recipe:
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


_PAPER_MANIAC = Recipe(
    epochs=200,
    batch_size=1,
    lr=1e-6,
    typed_edges=False,
    model={"hidden_channels": (672, 336), "latent_channels": 42, "aggr": "mean"},
)
_PAPER_MSRC9 = Recipe(
    epochs=500,
    batch_size=1,
    lr=1e-6,
    typed_edges=False,
    temporal_edges=False,
    model={"hidden_channels": (1280, 640), "latent_channels": 80, "aggr": "mean"},
)
_DEFAULT_MANIAC = Recipe(
    epochs=80,
    batch_size=32,
    lr=2e-3,
    weight_decay=1e-4,
    typed_edges=True,
    position_features=True,
    relation_changes=True,
    weighting="class",
    lr_schedule="cosine",
    ema_decay=0.995,
    model={
        "hidden_channels": (128, 64),
        "latent_channels": 32,
        "aggr": "add",
        "prediction_channels": 32,
        "set2set_steps": 3,
        "set2set_layers": 1,
        "prediction_hidden": 64,
    },
)
_DEFAULT_MSRC9 = Recipe(
    epochs=150,
    batch_size=16,
    lr=2e-3,
    weight_decay=1e-4,
    typed_edges=False,
    temporal_edges=False,
    lr_schedule="cosine",
    model={
        "hidden_channels": (128, 64),
        "latent_channels": 64,
        "aggr": "add",
        "variational": False,
    },
)

_RECIPES = {
    ("maniac", "paper"): _PAPER_MANIAC,
    ("maniac", "default"): _DEFAULT_MANIAC,
    ("msrc9", "paper"): _PAPER_MSRC9,
    ("msrc9", "default"): _DEFAULT_MSRC9,
}


def recipe_for(dataset: str, preset: str = "default") -> Recipe:
    """The named preset for a dataset; unknown names are refused with the choices."""
    if dataset not in DATASETS:
        raise ValueError(f"unknown dataset {dataset!r}; choose from {DATASETS}")
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {PRESETS}")
    return _RECIPES[dataset, preset]
