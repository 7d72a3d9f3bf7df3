"""The verified local cache of versions (``GNET_CACHE_DIR``), in front of any store.

A version is loaded from the cache only: it is first downloaded into a
private temporary folder (every file through ``store.read_bytes``, which
hashes as it reads), every checksum is verified, and then the folder is
renamed into ``<cache>/<name>/versions/<N>`` in one step — the cache is a
folder store, with the folder store's guarantees, so a replica killed
mid-download leaves nothing half-there and loading re-verifies every file.

:class:`CachingStore` wraps the remote store for the registry. While the
remote answers, listings and aliases come from it (the alias map read by
content on every poll — never by a timestamp) and the last alias map is
written to the cache. When it does not answer (``StoreUnavailableError``),
the last known versions and aliases are served from the cache, so a
replica starts and keeps answering with the object store down, says so in
``/readyz``, and catches up on the first poll after it returns.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import threading
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

from model_store import (
    PRODUCTION,
    AliasChange,
    GcReport,
    Manifest,
    ModelStore,
    ResolvedVersion,
    Store,
    StoreUnavailableError,
    VerifyReport,
)
from model_store._fs import atomic_write, fsync_dir, mkdir_durable
from model_store._manifest import MANIFEST, MANIFEST_DIGEST, digest_line
from model_store._publish import Sources
from model_store._staging import make_staging
from service.failures import public

log = logging.getLogger("gnet.cache")
LAST_KNOWN = "last-known.json"


class CachingStore:
    """A remote store read through a verified local folder (see the module docstring)."""

    def __init__(self, remote: Store, cache_dir: Path) -> None:
        self.remote = remote
        self.local = ModelStore(cache_dir)
        self.unavailable: str | None = None
        """Why the remote store cannot be read now (None: it can)."""
        self._lock = threading.Lock()
        self._seen: dict[str, list[int]] = {}

    @property
    def url(self) -> str:
        return self.remote.url

    def exists(self) -> bool:
        return self.remote.exists()

    # -- reads that fall back on the cache ------------------------------------------

    def _remote(self, call: Any, *args: Any) -> Any:
        try:
            result = call(*args)
        except StoreUnavailableError as error:
            if self.unavailable is None:
                log.warning("object store unavailable, serving from the cache: %s", error)
            self.unavailable = public(error)  # /readyz shows the kind, the log the text
            raise
        if self.unavailable is not None:
            log.info("object store %s is back", self.remote.url)
            self.unavailable = None
        return result

    def models(self) -> list[str]:
        try:
            names: list[str] = self._remote(self.remote.models)
        except StoreUnavailableError:
            return self.local.models()
        return names

    def versions(self, name: str) -> list[int]:
        try:
            versions: list[int] = self._remote(self.remote.versions, name)
        except StoreUnavailableError:
            known: list[int] = self._last_known(name).get("versions") or []
            return known
        self._seen[name] = versions
        return versions

    def aliases(self, name: str) -> dict[str, int]:
        try:
            aliases: dict[str, int] = self._remote(self.remote.aliases, name)
        except StoreUnavailableError:
            return dict(self._last_known(name).get("aliases") or {})
        self._remember(name, aliases)
        return aliases

    def manifest(self, name: str, version: int) -> Manifest:
        if self._cached(name, version):
            return self.local.manifest(name, version)
        manifest: Manifest = self._remote(self.remote.manifest, name, version)
        return manifest

    def load(
        self, name: str, version: int | None = None, alias: str | None = None
    ) -> ResolvedVersion:
        """Download (if needed), verify and rename into the cache; then load from the cache."""
        if version is None:
            version = self.remote.resolve(name, version, alias, verify=False).version
        if not self._cached(name, version):
            self._download(name, version)
        return self.local.load(name, version)

    def resolve(
        self,
        name: str,
        version: int | None = None,
        alias: str | None = None,
        *,
        verify: bool = True,
    ) -> ResolvedVersion:
        return (
            self.load(name, version, alias)
            if verify
            else self.remote.resolve(name, version, alias, verify=False)
        )

    def read_bytes(self, found: ResolvedVersion, relative: str) -> bytes:
        return self.local.read_bytes(found, relative)

    # -- writes and checks go to the remote store -------------------------------------

    def verify(self, name: str, version: int) -> VerifyReport:
        return self.remote.verify(name, version)

    def set_alias(
        self, name: str, alias: str, version: int, *, who: str | None = None
    ) -> AliasChange:
        return self.remote.set_alias(name, alias, version, who=who)

    def promote(
        self, name: str, version: int, *, alias: str = PRODUCTION, who: str | None = None
    ) -> AliasChange:
        return self.remote.promote(name, version, alias=alias, who=who)

    def remove_alias(self, name: str, alias: str, *, who: str | None = None) -> AliasChange:
        return self.remote.remove_alias(name, alias, who=who)

    def rollback(
        self, name: str, alias: str = PRODUCTION, *, who: str | None = None
    ) -> AliasChange:
        return self.remote.rollback(name, alias, who=who)

    def history(self, name: str, alias: str | None = None) -> list[AliasChange]:
        return self.remote.history(name, alias)

    def alias_at(self, name: str, alias: str, when: datetime) -> int | None:
        return self.remote.alias_at(name, alias, when)

    def version_of(self, name: str, alias: str) -> int:
        return self.remote.version_of(name, alias)

    def publish(self, name: str, files: Sources, **fields: Any) -> Manifest:
        return self.remote.publish(name, files, **fields)

    def delete(
        self, name: str, version: int, *, force: bool = False, who: str | None = None
    ) -> list[AliasChange]:
        return self.remote.delete(name, version, force=force, who=who)

    def gc(self, older_than: timedelta = timedelta(hours=1)) -> GcReport:
        return self.local.gc(older_than)

    # -- the cache itself -----------------------------------------------------------

    def _cached(self, name: str, version: int) -> bool:
        return (self.local.root / name / "versions" / str(version) / MANIFEST).is_file()

    def _download(self, name: str, version: int) -> None:
        found = self._remote(self.remote.load, name, version)  # verified in the store first
        with self._lock:  # one download per process at a time: cheap, and no double work
            if self._cached(name, version):
                return
            staging = make_staging(self.local.root, "fetch")
            try:
                for relative in sorted(found.manifest.files):
                    data = self._remote(self.remote.read_bytes, found, relative)  # hashed as read
                    target = staging / relative
                    target.parent.mkdir(parents=True, exist_ok=True)
                    with open(target, "xb") as out:
                        out.write(data)
                        out.flush()
                        os.fsync(out.fileno())
                manifest = found.manifest.to_json()
                (staging / MANIFEST).write_bytes(manifest)
                (staging / MANIFEST_DIGEST).write_bytes(digest_line(manifest))
                fsync_dir(staging)
                versions = self.local.root / name / "versions"
                mkdir_durable(versions)
                os.rename(staging, versions / str(version))
                fsync_dir(versions)
            finally:
                if staging.exists():
                    shutil.rmtree(staging, ignore_errors=True)
        log.info("cached %s:%s from %s", name, version, self.remote.url)

    def _last_known(self, name: str) -> dict[str, Any]:
        path = self.local.root / name / LAST_KNOWN
        try:
            known: dict[str, Any] = json.loads(path.read_text())
        except (FileNotFoundError, ValueError):
            return {}
        cached = set(self.local.versions(name)) if (self.local.root / name).is_dir() else set()
        known["versions"] = sorted(v for v in known.get("versions", []) if v in cached)
        known["aliases"] = {a: v for a, v in known.get("aliases", {}).items() if v in cached}
        return known

    def _remember(self, name: str, aliases: dict[str, int]) -> None:
        """Write the alias map (and versions) last read, when it changed: the offline start."""
        path = self.local.root / name / LAST_KNOWN
        versions = self._seen.get(name, [])
        body = json.dumps({"aliases": aliases, "versions": versions}, sort_keys=True).encode()
        try:
            if path.read_bytes() == body:
                return
        except FileNotFoundError:
            mkdir_durable(path.parent)
        atomic_write(path, body)
