"""A small temporal model, freshly initialised (seeded), published the way the project
publishes one (``publish_exported`` + ``temporal_exports``: the step and the window
encoder, each behind the parity gate). Shared by the tests that serve it; what they
check — the export, the service's fold, the streams — needs no accuracy."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from model_store import Manifest, ModelStore
from scene_graph import InputSpec, Sequence
from training.checkpoint import save_checkpoint
from training.data.maniac import ACTIONS
from training.model.temporal import TemporalConfig, TemporalGNet
from training.parity import ParityReport
from training.publish import publish_exported, temporal_exports

CLASSES = list(ACTIONS)


def small_temporal(spec: InputSpec, seed: int) -> TemporalGNet:
    torch.manual_seed(seed)
    config = TemporalConfig(
        in_channels=spec.num_node_features,
        num_recognition_classes=len(CLASSES),
        num_prediction_classes=len(CLASSES),
        num_edge_types=spec.num_edge_types,
        hidden_channels=(32, 32),
        embedding_channels=16,
        recurrent_channels=16,
    )
    return TemporalGNet(config).eval()


def publish_temporal(
    store: ModelStore,
    model: TemporalGNet,
    spec: InputSpec,
    demos: list[Sequence],
    data_root: Path,
    **options: Any,
) -> tuple[Manifest, dict[str, ParityReport]]:
    """``model`` published as ``temporal`` (alias production), gated on ``demos``."""
    return publish_exported(
        store,
        "temporal",
        family="temporal",
        spec=spec,
        classes={"recognition": CLASSES, "prediction": CLASSES},
        exports=temporal_exports(model, spec, CLASSES, demos),
        write_checkpoint=lambda folder: save_checkpoint(folder, model, spec, CLASSES, {}),
        training={"dataset": "maniac", "model": model.config.to_dict()},
        metrics={},
        dataset="maniac",
        data_root=data_root,
        alias="production",
        **options,
    )
