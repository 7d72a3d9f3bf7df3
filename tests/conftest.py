"""Shared fixtures. The real datasets are required: a missing folder fails loudly."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from gnet_testing.seaweedfs import SeaweedFS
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


@pytest.fixture(scope="session")
def seaweedfs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SeaweedFS]:
    """One real SeaweedFS S3 server for the whole session; AWS_* point at it meanwhile."""
    server = SeaweedFS(tmp_path_factory.mktemp("seaweedfs")).start()
    saved = {key: os.environ.get(key) for key in server.env()}
    os.environ.update(server.env())
    try:
        yield server
    finally:
        server.stop()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
