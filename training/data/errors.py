"""The error a loader raises for a missing or malformed file: it names the file."""

from __future__ import annotations

from pathlib import Path


class DatasetError(Exception):
    """A dataset file is missing or malformed; ``path`` is the file at fault."""

    def __init__(self, path: Path, message: str) -> None:
        super().__init__(f"{path}: {message}")
        self.path = path
