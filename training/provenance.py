"""Where a model came from: the code's git commit and a fingerprint of its data."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

from training.paths import REPO_ROOT

DATA_FILES = {
    "maniac": ("maniac", "**/GraphML.xml"),
    "msrc9": ("msrc_9", "MSRC_9_*.txt"),
}


def data_fingerprint(dataset: str, data_root: Path) -> str:
    """sha256 over the dataset's files: their paths relative to the root and their bytes."""
    folder, pattern = DATA_FILES[dataset]
    digest = hashlib.sha256()
    files = sorted((data_root / folder).glob(pattern))
    if not files:
        raise FileNotFoundError(f"no {pattern} under {data_root / folder}")
    for path in files:
        digest.update(str(path.relative_to(data_root)).encode() + b"\0")
        digest.update(path.read_bytes())
    return f"sha256:{digest.hexdigest()}"


def git_commit() -> str | None:
    """``HEAD``'s commit, suffixed ``-dirty`` with uncommitted changes; None outside git."""
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return f"{commit}-dirty" if dirty else commit
