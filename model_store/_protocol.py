"""The store protocol: the operations the CLI, training and serving use, on any backend.

Two backends implement it, each in its own module: the folder store
(``ModelStore``, ``_store``) and object storage (``S3Store``, ``_s3_store``).
``open_store`` (``_factory``) picks one from a URL, and with a cache folder
wraps it in the verified cache (``CachingStore``, ``_cache``), which is a
store too. Both keep the same
guarantees: a version is visible only once complete, version numbers are
distinct and never reused, alias moves are atomic and logged, every read
is checked against the manifest.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from datetime import datetime, timedelta
from typing import Any, Protocol

from model_store._history import AliasChange
from model_store._manifest import Manifest
from model_store._names import PRODUCTION
from model_store._publish import Sources
from model_store._resolved import ResolvedVersion
from model_store._staging import GcReport
from model_store._verify import VerifyReport


class Store(Protocol):
    """A versioned model registry (see ``model_store`` for the guarantees)."""

    @property
    def url(self) -> str:
        """Where the store is: a folder, or ``s3://bucket/prefix``."""

    def exists(self) -> bool:
        """Whether the folder or bucket exists (raises ``StoreUnavailableError`` if unreachable)."""

    @property
    def offline(self) -> str | None:
        """Why reads come from a local copy now (a caching store whose source is down).

        None while the store itself answers; the folder and S3 backends always say None.
        """

    def models(self) -> list[str]: ...

    def versions(self, name: str) -> list[int]: ...

    def aliases(self, name: str) -> dict[str, int]: ...

    def aliases_from_history(self, name: str) -> dict[str, int]:
        """The alias map the history replays to, for a reader that cannot read ``aliases()``.

        The history is the source of truth and outlives a garbled alias map;
        ``IntegrityError`` when it cannot be read either.
        """

    def history(self, name: str, alias: str | None = None) -> list[AliasChange]: ...

    def alias_at(self, name: str, alias: str, when: datetime) -> int | None: ...

    def version_of(self, name: str, alias: str) -> int: ...

    def set_alias(
        self, name: str, alias: str, version: int, *, who: str | None = None
    ) -> AliasChange: ...

    def promote(
        self, name: str, version: int, *, alias: str = PRODUCTION, who: str | None = None
    ) -> AliasChange: ...

    def remove_alias(self, name: str, alias: str, *, who: str | None = None) -> AliasChange: ...

    def rollback(
        self, name: str, alias: str = PRODUCTION, *, who: str | None = None
    ) -> AliasChange: ...

    def resolve(
        self,
        name: str,
        version: int | None = None,
        alias: str | None = None,
        *,
        verify: bool = True,
    ) -> ResolvedVersion: ...

    def load(
        self, name: str, version: int | None = None, alias: str | None = None
    ) -> ResolvedVersion: ...

    def manifest(self, name: str, version: int) -> Manifest: ...

    def verify(self, name: str, version: int) -> VerifyReport: ...

    def read_bytes(self, found: ResolvedVersion, relative: str) -> bytes:
        """One listed file, hashed as it is read; ``ChecksumMismatchError`` if it differs."""

    def read_chunks(self, found: ResolvedVersion, relative: str) -> Iterator[bytes]:
        """One listed file in chunks (never whole in memory), hashed as they pass.

        ``ChecksumMismatchError`` after the last chunk if it differs: keep what
        was written only once the iteration ended without an error.
        """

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
    ) -> Manifest: ...

    def delete(
        self, name: str, version: int, *, force: bool = False, who: str | None = None
    ) -> list[AliasChange]: ...

    def gc(self, older_than: timedelta = ...) -> GcReport: ...
