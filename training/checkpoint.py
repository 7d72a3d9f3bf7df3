"""A trained model on disk: weights as safetensors, everything else as JSON.

``model.safetensors`` holds the weights (never a pickle); ``model.json`` the
network config, the input spec and the class names, which are all that is
needed to rebuild the network and to featurize its inputs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from safetensors.torch import load_file, save_file

from scene_graph import InputSpec
from training.model import GNet, GNetConfig
from training.model.temporal import TemporalGNet

WEIGHTS = "model.safetensors"
DESCRIPTION = "model.json"


def save_checkpoint(
    folder: Path,
    model: GNet | TemporalGNet,
    spec: InputSpec,
    classes: list[str],
    extra: dict[str, Any],
) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    state = {name: tensor.detach().contiguous() for name, tensor in model.state_dict().items()}
    save_file(state, str(folder / WEIGHTS))
    description = {
        "family": "temporal" if isinstance(model, TemporalGNet) else "gnet",
        "model": model.config.to_dict(),
        "spec": spec.model_dump(),
        "classes": {"recognition": classes, "prediction": classes},
        **extra,
    }
    (folder / DESCRIPTION).write_text(json.dumps(description, indent=2) + "\n")


def load_checkpoint(folder: Path) -> tuple[GNet, InputSpec, list[str]]:
    description = json.loads((folder / DESCRIPTION).read_text())
    model = GNet(GNetConfig.from_dict(description["model"]))
    model.load_state_dict(load_file(str(folder / WEIGHTS)))
    model.eval()
    return model, InputSpec(**description["spec"]), description["classes"]["recognition"]
