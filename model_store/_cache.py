"""``CachingStore``: any store read through a verified local folder (``open_store(cache_dir=…)``).

A version is loaded from the cache only: it is first copied into the cache
folder (``_cache_folder``: streamed through the source's ``read_chunks``,
which hashes as it reads, staged, and installed by the folder store's own
rename), and loading then re-verifies every file there. A replica killed
mid-copy leaves nothing half-there.

While the source answers, listings and aliases come from it (the alias map
read by content on every poll, never by a timestamp) and the last alias map
is written to the cache. When it does not answer (``StoreUnavailableError``),
the last known versions and aliases are served from the cache, so a replica
starts and keeps answering with the object store down, says why in
``offline`` (``/readyz`` shows it), and catches up on the first poll after
the source returns. Writes and ``verify`` always go to the source.

Eviction: with ``max_bytes`` the least recently loaded versions are removed
after each copy until the cache fits, never one that an alias or ``latest``
names, nor one that ``pinned()`` returns (the service passes the versions it
serves, is loading, or that a live sequence runs on).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any, TypeVar

from model_store._cache_folder import CacheFolder, Pin
from model_store._exceptions import StoreUnavailableError, VersionNotFoundError
from model_store._history import AliasChange
from model_store._manifest import Manifest
from model_store._names import LATEST, PRODUCTION
from model_store._protocol import Store
from model_store._publish import Sources
from model_store._resolved import ResolvedVersion
from model_store._staging import GcReport
from model_store._verify import VerifyReport

log = logging.getLogger("gnet.cache")
T = TypeVar("T")


class CachingStore:
    """A store read through a verified local cache (see the module docstring)."""

    def __init__(
        self,
        source: Store,
        cache_dir: str | Path,
        *,
        max_bytes: int | None = None,
        pinned: Callable[[], Iterable[Pin]] | None = None,
    ) -> None:
        self.source = source
        self.cache = CacheFolder(cache_dir, max_bytes)
        self.pinned = pinned or (lambda: ())
        self._offline: str | None = None
        self._lock = threading.Lock()  # one copy at a time per process: no double work
        self._seen: dict[str, list[int]] = {}

    def __repr__(self) -> str:
        return f"CachingStore({self.source!r}, {str(self.cache.root)!r})"

    @property
    def url(self) -> str:
        return self.source.url

    def exists(self) -> bool:
        return self.source.exists()

    @property
    def offline(self) -> str | None:
        """Why the source cannot be read now and the cache answers (None: it can)."""
        return self._offline

    # -- reads that fall back on the cache ------------------------------------------

    def _ask(self, call: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        try:
            result = call(*args, **kwargs)
        except StoreUnavailableError as error:
            if self._offline is None:
                log.warning("object store unavailable, serving from the cache: %s", error)
            # /readyz shows the kind only; the text (endpoint, bucket) is in the log above
            self._offline = f"{type(error).__name__}; details in the server log"
            raise
        if self._offline is not None:
            log.info("object store %s is back", self.source.url)
            self._offline = None
        return result

    def models(self) -> list[str]:
        try:
            return self._ask(self.source.models)
        except StoreUnavailableError:
            return self.cache.store.models()

    def versions(self, name: str) -> list[int]:
        try:
            versions = self._ask(self.source.versions, name)
        except StoreUnavailableError:
            known: list[int] = self.cache.last_known(name).get("versions") or []
            return known
        self._seen[name] = versions
        return versions

    def aliases(self, name: str) -> dict[str, int]:
        try:
            aliases = self._ask(self.source.aliases, name)
        except StoreUnavailableError:
            return dict(self.cache.last_known(name).get("aliases") or {})
        self.cache.remember(name, aliases, self._seen.get(name, []))
        return aliases

    def aliases_from_history(self, name: str) -> dict[str, int]:
        # no fallback on the cache: asked only after aliases() had an answer (a garbled
        # one) from the source, so the source is up
        return self._ask(self.source.aliases_from_history, name)

    def version_of(self, name: str, alias: str) -> int:
        try:
            return self._ask(self.source.version_of, name, alias)
        except StoreUnavailableError:
            known = self.versions(name) if alias == LATEST else []
            version = known[-1] if known else self.aliases(name).get(alias)
            if version is None:
                raise
            return version

    def manifest(self, name: str, version: int) -> Manifest:
        if self.cache.holds(name, version):
            return self.cache.store.manifest(name, version)
        return self._ask(self.source.manifest, name, version)

    def load(
        self, name: str, version: int | None = None, alias: str | None = None
    ) -> ResolvedVersion:
        """Copy in (if needed), verify and load from the cache; by number, alias or default."""
        if version is None:
            if alias is None:
                alias = PRODUCTION if PRODUCTION in self.aliases(name) else LATEST
            version = self.version_of(name, alias)
        for _ in range(2):  # a version evicted by another process sharing the folder: again
            if not self.cache.holds(name, version):
                self._copy_in(name, version)
            try:
                found = self.cache.store.load(name, version)
            except VersionNotFoundError:
                continue
            self.cache.touch(name, version)
            return found
        return self.cache.store.load(name, version)

    def resolve(
        self,
        name: str,
        version: int | None = None,
        alias: str | None = None,
        *,
        verify: bool = True,
    ) -> ResolvedVersion:
        if verify:
            return self.load(name, version, alias)
        return self._ask(self.source.resolve, name, version, alias, verify=False)

    def read_bytes(self, found: ResolvedVersion, relative: str) -> bytes:
        return self.cache.store.read_bytes(found, relative)

    def read_chunks(self, found: ResolvedVersion, relative: str) -> Iterator[bytes]:
        return self.cache.store.read_chunks(found, relative)

    def _copy_in(self, name: str, version: int) -> None:
        # The manifest is checked against its digest here; every file is hashed as it
        # streams in, and once more by the load from the cache.
        found = self._ask(self.source.resolve, name, version, None, verify=False)
        with self._lock:
            if self.cache.holds(name, version):
                return
            self._ask(self.cache.fill, self.source, found)
            self.cache.touch(name, version)
            log.info("cached %s:%s from %s", name, version, self.source.url)
            keep = {(name, version), *self.cache.pinned_by_aliases(), *self.pinned()}
            self.cache.evict(keep)

    # -- writes and checks go to the source -------------------------------------------

    def verify(self, name: str, version: int) -> VerifyReport:
        return self.source.verify(name, version)

    def set_alias(
        self, name: str, alias: str, version: int, *, who: str | None = None
    ) -> AliasChange:
        return self.source.set_alias(name, alias, version, who=who)

    def promote(
        self, name: str, version: int, *, alias: str = PRODUCTION, who: str | None = None
    ) -> AliasChange:
        return self.source.promote(name, version, alias=alias, who=who)

    def remove_alias(self, name: str, alias: str, *, who: str | None = None) -> AliasChange:
        return self.source.remove_alias(name, alias, who=who)

    def rollback(
        self, name: str, alias: str = PRODUCTION, *, who: str | None = None
    ) -> AliasChange:
        return self.source.rollback(name, alias, who=who)

    def history(self, name: str, alias: str | None = None) -> list[AliasChange]:
        return self.source.history(name, alias)

    def alias_at(self, name: str, alias: str, when: datetime) -> int | None:
        return self.source.alias_at(name, alias, when)

    def publish(
        self,
        name: str,
        files: Sources,
        *,
        training: Mapping[str, Any],
        data_fingerprint: str,
        input_spec: Mapping[str, Any],
        classes: Mapping[str, list[str]],
        metrics: Mapping[str, Any] | None = None,
        onnx: Mapping[str, Any] | None = None,
        git_commit: str | None = None,
        family: str = "gnet",
        on_phase: Callable[[str], None] | None = None,
    ) -> Manifest:
        return self.source.publish(
            name,
            files,
            training=training,
            data_fingerprint=data_fingerprint,
            input_spec=input_spec,
            classes=classes,
            metrics=metrics,
            onnx=onnx,
            git_commit=git_commit,
            family=family,
            on_phase=on_phase,
        )

    def delete(
        self, name: str, version: int, *, force: bool = False, who: str | None = None
    ) -> list[AliasChange]:
        return self.source.delete(name, version, force=force, who=who)

    def gc(self, older_than: timedelta = timedelta(hours=1)) -> GcReport:
        """The cache's own leftovers (a copy cut short); the source's gc is the source's."""
        return self.cache.store.gc(older_than)
