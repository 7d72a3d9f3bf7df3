"""``--dataset``: a built-in dataset's name or a path, opened as a :class:`Dataset`.

Apart from :mod:`training.data.dataset` because it imports every converter, and every
converter imports that module: here nothing imports back.
"""

from __future__ import annotations

from pathlib import Path

from training.data.dataset import Dataset, maniac_dataset
from training.data.folder import load_folder
from training.data.msrc9 import msrc9_dataset

BUILTIN = ("maniac", "msrc9")


def is_path_argument(value: str) -> bool:
    """A ``--dataset`` value that names a folder or file rather than a built-in dataset."""
    return value not in BUILTIN


def open_dataset(value: str, data_root: Path, quiet: bool = False) -> Dataset:
    """``maniac`` or ``msrc9`` (from ``data_root``), or a folder / ``.jsonl`` file of the
    API's JSON."""
    if value == "maniac":
        return maniac_dataset(data_root)
    if value == "msrc9":
        return msrc9_dataset(data_root)
    return load_folder(Path(value), announce=None if quiet else print)
