"""Where things live in a store folder, and the version counter.

::

    <root>/
      .staging/                      versions being built or deleted
      <name>/
        .lock                        flock'ed by every writer of this model
        last_version                 highest number ever assigned (never reused)
        aliases.json                 {"production": 3, ...}
        history.jsonl                one line per alias change
        versions/<N>/                one published version, immutable
          manifest.json  manifest.sha256  <the published files …>

Version folders are named by their canonical decimal number; anything else
in ``versions/`` (a stray file, ``007``) is not a version and is ignored.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from model_store._fs import atomic_write

VERSIONS = "versions"
COUNTER = "last_version"
_CANONICAL = re.compile(r"[1-9][0-9]*")


def default_store_root() -> Path:
    """``$GNET_STORE``, else ``store/`` relative to the current folder."""
    return Path(os.environ.get("GNET_STORE") or "store")


def list_versions(model_dir: Path) -> list[int]:
    """The visible versions of a model, ascending."""
    try:
        entries = list((model_dir / VERSIONS).iterdir())
    except FileNotFoundError:
        return []
    return sorted(int(e.name) for e in entries if _CANONICAL.fullmatch(e.name) and e.is_dir())


def read_counter(model_dir: Path) -> int:
    """The highest version ever assigned (0 when none, or when the file is unreadable)."""
    try:
        return int((model_dir / COUNTER).read_text().strip() or 0)
    except (FileNotFoundError, ValueError):
        return 0


def next_version(model_dir: Path) -> int:
    """One more than anything ever assigned or visible; call under the model lock."""
    return max([read_counter(model_dir), *list_versions(model_dir)]) + 1


def raise_counter(model_dir: Path, version: int) -> None:
    """Record that ``version`` was assigned, so it is never handed out again."""
    if read_counter(model_dir) < version:
        atomic_write(model_dir / COUNTER, f"{version}\n".encode())
