"""Argument types of the training commands, checked when the command line is parsed.

A bad number (``--epochs -3``) or a ``--dataset`` that is neither a known name
nor an existing path is a usage error (one line, exit 2) before anything is
loaded, never a traceback after the data was read.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

from training.recipe import DATASETS


def integer(minimum: int, what: str = "") -> Callable[[str], int]:
    """An ``int`` of at least ``minimum`` (``what`` names a second allowed value, e.g. 0)."""

    def convert(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum and not (what == "0" and value == 0):
            also = " (or 0)" if what == "0" else ""
            raise argparse.ArgumentTypeError(f"must be at least {minimum}{also}, got {value}")
        return value

    convert.__name__ = "integer"
    return convert


def number(positive: bool) -> Callable[[str], float]:
    """A finite ``float``, greater than 0 (``positive``) or at least 0."""

    def convert(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or value < 0 or (positive and value == 0):
            bound = "greater than 0" if positive else "at least 0"
            raise argparse.ArgumentTypeError(f"must be a finite number {bound}, got {text}")
        return value

    convert.__name__ = "number"
    return convert


def dataset(names: tuple[str, ...] = DATASETS) -> Callable[[str], str]:
    """A built-in dataset's name, or a folder / ``.jsonl`` file of the API's sequence JSON."""

    def convert(text: str) -> str:
        if text in names:
            return text
        path = Path(text)
        if path.is_dir() or (path.is_file() and path.suffix == ".jsonl"):
            return text
        raise argparse.ArgumentTypeError(
            f"{text!r} is neither {', '.join(names)} nor an existing folder or .jsonl file"
        )

    convert.__name__ = "dataset"
    return convert


def scheduler_address(text: str) -> str:
    """A Dask scheduler's address, ``tcp://HOST:PORT`` (checked here, reached later)."""
    scheme, _, rest = text.partition("://")
    host, _, port = rest.rpartition(":")
    if scheme not in ("tcp", "tls") or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected tcp://HOST:PORT, got {text!r}")
    return text


POSITIVE = integer(1)
SEED = integer(0)
FOLDS = integer(2)
RATE = number(positive=True)
WEIGHT = number(positive=False)
