"""Shared fixtures. The real datasets are required: a missing folder fails loudly."""

from __future__ import annotations

from pathlib import Path

import pytest

from training.paths import data_dir


@pytest.fixture(scope="session")
def data_root() -> Path:
    root = data_dir()
    if not (root / "maniac").is_dir() or not (root / "msrc_9").is_dir():
        pytest.fail(
            f"datasets not found under {root}: set GNET_DATA_DIR or lay ../shared/datasets "
            "beside the repository",
            pytrace=False,
        )
    return root
