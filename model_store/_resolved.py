"""What ``resolve`` hands to serving: a manifest, and where the version lives.

``location`` names the version in any backend (a folder, or
``s3://bucket/prefix/name/versions/N``); ``path`` is set only for the folder
store. Serving reads files through ``store.read_bytes(found, path)``, which
hashes as it reads; ``file()`` is the folder store's local path, and only
for paths the manifest lists, so nothing opens a file the store has not
checksummed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from model_store._exceptions import FileNotListedError, StoreError
from model_store._manifest import FileEntry, Manifest
from model_store._names import validate_relpath


@dataclass(frozen=True)
class ResolvedVersion:
    """A version found (and, unless asked otherwise, verified) for loading."""

    manifest: Manifest
    location: str
    alias: str | None = None
    """The alias it was resolved through, if any (``latest`` included)."""
    path: Path | None = None
    """The version's folder (folder store only; None in object storage)."""

    @property
    def name(self) -> str:
        return self.manifest.name

    @property
    def version(self) -> int:
        return self.manifest.version

    def entry(self, relative: str) -> FileEntry:
        """The manifest's size and sha256 of one file; only paths the manifest lists."""
        validate_relpath(relative)
        if relative not in self.manifest.files:
            raise FileNotListedError(
                f"{self.name}:{self.version} has no file {relative!r}; "
                f"files: {sorted(self.manifest.files)}",
                name=self.name,
                version=self.version,
                file=relative,
            )
        return self.manifest.files[relative]

    def file(self, relative: str) -> Path:
        """The absolute local path of a listed file (folder store only)."""
        self.entry(relative)
        if self.path is None:
            raise StoreError(
                f"{self.name}:{self.version} lives in object storage ({self.location}); "
                "read its files with store.read_bytes",
                name=self.name,
                version=self.version,
                file=relative,
            )
        return self.path / relative
