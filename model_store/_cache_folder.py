"""The cache folder of a caching store: verified copies, the last alias maps, LRU eviction.

The folder is a folder store (``ModelStore``), and a version gets into it the
way a published one does: its files are written into a private staging
folder (streamed from the source store and hashed as they pass, never whole
in memory), fsynced, and the folder is renamed to ``versions/<N>`` under the
model's lock by the publisher's own ``install``. A process killed mid-copy
leaves a staging folder that ``gc`` removes, never a half version.

Beside the versions, ``<name>/last-known.json`` keeps the alias map and the
versions last read from the source: what a replica starts from, and pins,
while the source is down.

Eviction (``max_bytes``, from ``GNET_CACHE_MAX_MB``): after each copy, the
least recently used versions (the version folder's mtime, touched on every
load) are deleted through the store's own ``delete`` until the cache fits —
except those ``keep`` names. A cache that cannot fit without removing a kept
version stays over its limit and says so.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from model_store._exceptions import IntegrityError, StoreError
from model_store._fs import atomic_write, locked, mkdir_durable, write_chunks
from model_store._layout import VERSIONS
from model_store._protocol import Store
from model_store._publish import install, stage_files
from model_store._resolved import ResolvedVersion
from model_store._staging import make_staging
from model_store._store import ModelStore

log = logging.getLogger("gnet.cache")
LAST_KNOWN = "last-known.json"
Pin = tuple[str, int]


def _quiet(_: str) -> None:
    """No progress output for a cache fill."""


@dataclass(frozen=True)
class Cached:
    name: str
    version: int
    size: int
    used: int  # the version folder's mtime (ns): its last load


class CacheFolder:
    """One cache folder (see the module docstring)."""

    def __init__(self, root: str | os.PathLike[str], max_bytes: int | None = None) -> None:
        self.store = ModelStore(root)
        self.root = self.store.root
        self.max_bytes = max_bytes
        self._last_use = 0

    def holds(self, name: str, version: int) -> bool:
        return (self.root / name / VERSIONS / str(version) / "manifest.json").is_file()

    def touch(self, name: str, version: int) -> None:
        """Mark a version used now (what the LRU order reads)."""
        # An explicit time, one nanosecond past the last at least: the kernel's own "now"
        # for utime is coarse (a clock tick), and two loads within one tick would tie.
        self._last_use = max(time.time_ns(), self._last_use + 1)
        # evicted meanwhile by another process sharing the folder: load copies it again
        with contextlib.suppress(FileNotFoundError):
            os.utime(self.root / name / VERSIONS / str(version), ns=(self._last_use,) * 2)

    def fill(self, source: Store, found: ResolvedVersion) -> None:
        """Copy a version of ``source`` in: staged, hashed as it streams, then installed."""
        staging = make_staging(self.root, "fetch")
        try:

            def copy(relative: str, target: Path) -> tuple[int, str]:
                return write_chunks(source.read_chunks(found, relative), target)

            entries = stage_files(staging, sorted(found.manifest.files), copy, _quiet)
            if entries != found.manifest.files:  # read_chunks refuses first; a last check
                raise IntegrityError(
                    f"{found.name}:{found.version}: the copy differs from its manifest",
                    name=found.name,
                    version=found.version,
                )
            model_dir = self.root / found.name
            mkdir_durable(model_dir / VERSIONS)
            with locked(model_dir):
                if not self.holds(found.name, found.version):  # another process was quicker
                    install(self.root, staging, found.manifest, _quiet)
        finally:
            if staging.exists():  # anything but a finished install
                shutil.rmtree(staging, ignore_errors=True)

    # -- eviction ----------------------------------------------------------------

    def contents(self) -> list[Cached]:
        """Every cached version with its size (files listed in its manifest) and last use."""
        found = []
        for name in self.store.models():
            for version in self.store.versions(name):
                folder = self.root / name / VERSIONS / str(version)
                try:
                    manifest = self.store.manifest(name, version)
                    used = folder.stat().st_mtime_ns
                except (StoreError, FileNotFoundError):
                    continue  # damaged or just evicted: load re-copies it when asked
                size = sum(entry.size for entry in manifest.files.values())
                found.append(Cached(name, version, size, used))
        return found

    def evict(self, keep: set[Pin]) -> list[Pin]:
        """Delete least recently used versions not in ``keep`` until the cache fits."""
        if self.max_bytes is None:
            return []
        cached = sorted(self.contents(), key=lambda c: c.used)
        total = sum(c.size for c in cached)
        evicted: list[Pin] = []
        for entry in cached:
            if total <= self.max_bytes:
                break
            if (entry.name, entry.version) in keep:
                continue
            self.store.delete(entry.name, entry.version)
            total -= entry.size
            evicted.append((entry.name, entry.version))
            log.info(
                "evicted %s:%s from the cache (%d bytes)", entry.name, entry.version, entry.size
            )
        if total > self.max_bytes:
            log.warning(
                "cache %s holds %d bytes, over its %d: every version left is pinned",
                self.root,
                total,
                self.max_bytes,
            )
        return evicted

    # -- what the source said last ---------------------------------------------------

    def _known(self, name: str) -> dict[str, Any]:
        try:
            known: dict[str, Any] = json.loads((self.root / name / LAST_KNOWN).read_text())
        except (FileNotFoundError, ValueError):
            return {}
        return known

    def last_known(self, name: str) -> dict[str, Any]:
        """The alias map and versions last read, limited to the versions held here."""
        known = self._known(name)
        if not known:
            return {}
        held = set(self.store.versions(name)) if (self.root / name / VERSIONS).is_dir() else set()
        known["versions"] = sorted(v for v in known.get("versions", []) if v in held)
        known["aliases"] = {a: v for a, v in known.get("aliases", {}).items() if v in held}
        return known

    def remember(self, name: str, aliases: dict[str, int], versions: list[int]) -> None:
        """Write the alias map and versions just read, when they changed: the offline start."""
        path = self.root / name / LAST_KNOWN
        body = json.dumps({"aliases": aliases, "versions": versions}, sort_keys=True).encode()
        try:
            if path.read_bytes() == body:
                return
        except FileNotFoundError:
            mkdir_durable(path.parent)
        atomic_write(path, body)

    def pinned_by_aliases(self) -> set[Pin]:
        """Versions an alias names (``latest`` included), as last read: never evicted."""
        pins: set[Pin] = set()
        for name in self.store.models():
            known = self._known(name)  # all of it: the latest may not be held (yet)
            pins.update((name, int(v)) for v in known.get("aliases", {}).values())
            if known.get("versions"):
                pins.add((name, max(int(v) for v in known["versions"])))
        return pins
