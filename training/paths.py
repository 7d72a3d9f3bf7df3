"""Where the datasets live: ``GNET_DATA_DIR``, by default ``../shared/datasets``.

The data are read in place and never copied into the repository or fetched.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA_DIR = REPO_ROOT.parent / "shared" / "datasets"


def data_dir() -> Path:
    """The dataset root from ``GNET_DATA_DIR``, else the shared folder beside the repo."""
    return Path(os.environ.get("GNET_DATA_DIR", DEFAULT_DATA_DIR)).expanduser()
