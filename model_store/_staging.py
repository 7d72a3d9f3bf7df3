"""Staging folders: where a version is built before it is renamed into place.

A staging folder lives in ``<root>/.staging/`` (same filesystem, so the final
``os.rename`` is atomic) and its name says who owns it:
``<kind>.<host>.<pid>.<process start time>.<random>``. The owner is in the
name rather than in a pid file so that it exists from the very first moment
(a pid file could be missing if the publisher dies right after ``mkdir``).

``gc`` removes a staging folder only when it is older than a threshold *and*
its owner is dead: same host, and either no process with that pid or one that
started at another time (the pid was reused) or a zombie. Folders of another
host cannot be checked and are removed on age alone. Deleted versions pass
through here too (``trash``), so a delete interrupted midway is finished by
``gc``.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import shutil
import socket
import time
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path

STAGING = ".staging"
_OWNER = re.compile(r"(?P<kind>[a-z]+)\.(?P<host>[A-Za-z0-9-]+)\.(?P<pid>\d+)\.(?P<start>\d+)\.")


def host_tag() -> str:
    """The hostname reduced to characters that are safe in a folder name."""
    return re.sub(r"[^A-Za-z0-9-]", "", socket.gethostname())[:32] or "host"


def _proc_stat(pid: int) -> tuple[str, int] | None:
    """``(state, start time in clock ticks)`` from ``/proc/<pid>/stat``, None if unreadable."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rpartition(")")[2].split()
    try:
        return fields[0], int(fields[19])
    except (IndexError, ValueError):
        return None


def process_start(pid: int) -> int:
    """The start time of ``pid`` (0 where ``/proc`` is not available)."""
    stat = _proc_stat(pid)
    return stat[1] if stat else 0


def process_alive(pid: int, start: int) -> bool:
    """Whether the process that made a staging folder on this host still runs."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    stat = _proc_stat(pid)
    if stat is None:
        return True
    state, started = stat
    return state not in ("Z", "X") and (start == 0 or started == start)


def make_staging(root: Path, kind: str) -> Path:
    """Create a fresh staging folder owned by this process."""
    staging = root / STAGING
    staging.mkdir(parents=True, exist_ok=True)
    pid = os.getpid()
    path = staging / f"{kind}.{host_tag()}.{pid}.{process_start(pid)}.{secrets.token_hex(6)}"
    path.mkdir()
    return path


def trash_path(root: Path) -> Path:
    """A fresh name in the staging area for a version being deleted (not created)."""
    pid = os.getpid()
    return root / STAGING / f"trash.{host_tag()}.{pid}.{process_start(pid)}.{secrets.token_hex(6)}"


def owner_alive(name: str) -> bool | None:
    """True/False for a folder of this host, None when it cannot be told."""
    match = _OWNER.match(name)
    if not match or match["host"] != host_tag():
        return None
    return process_alive(int(match["pid"]), int(match["start"]))


@dataclass
class GcReport:
    """What ``gc`` did with each staging folder it found."""

    removed: list[str] = field(default_factory=list)
    kept_alive: list[str] = field(default_factory=list)
    kept_recent: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, list[str]]:
        return {
            "removed": self.removed,
            "kept_alive": self.kept_alive,
            "kept_recent": self.kept_recent,
            "failed": self.failed,
        }


def collect(root: Path, older_than: timedelta) -> GcReport:
    """Remove the stale staging folders of dead publishers (and unfinished deletes)."""
    report = GcReport()
    staging = root / STAGING
    if not staging.is_dir():
        return report
    now = time.time()
    for entry in sorted(staging.iterdir()):
        try:
            age = now - entry.lstat().st_mtime
        except FileNotFoundError:
            continue
        if age < older_than.total_seconds():
            report.kept_recent.append(entry.name)
            continue
        if owner_alive(entry.name):
            report.kept_alive.append(entry.name)
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                entry.unlink()
        (report.failed if entry.exists() else report.removed).append(entry.name)
    return report
