"""The published figures (Akyol et al., ICAR 2021, Tables I and II), test accuracy in %."""

from __future__ import annotations

PAPER: dict[str, dict[str, dict[str, float]]] = {
    "maniac": {
        "recognition": {"val": 77.77, "test": 77.56},
        "prediction": {"val": 66.20, "test": 65.34},
        "recognition_only": {"val": 80.28, "test": 72.44},
        "prediction_only": {"val": 64.08, "test": 59.38},
        "sec_based": {"test": 75.87},
    },
    "msrc9": {
        "recognition": {"test": 95.4},
        "wl_subtree": {"test": 92.1},
        "diffusion_hellinger": {"test": 91.6},
        "diffusion_total_variation": {"test": 91.6},
        "propagation_kernel": {"test": 90.0},
    },
}
