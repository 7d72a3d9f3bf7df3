"""What ``resolve`` hands to serving: a manifest and the folder it describes.

``file()`` only hands out paths the manifest lists, so serving never opens a
file the store has not checksummed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from model_store._exceptions import FileNotListedError
from model_store._manifest import Manifest
from model_store._names import validate_relpath


@dataclass(frozen=True)
class ResolvedVersion:
    """A version found (and, unless asked otherwise, verified) for loading."""

    manifest: Manifest
    path: Path
    alias: str | None = None
    """The alias it was resolved through, if any (``latest`` included)."""

    @property
    def name(self) -> str:
        return self.manifest.name

    @property
    def version(self) -> int:
        return self.manifest.version

    def file(self, relative: str) -> Path:
        """The absolute path of a file of this version; only paths the manifest lists."""
        validate_relpath(relative)
        if relative not in self.manifest.files:
            raise FileNotListedError(
                f"{self.name}:{self.version} has no file {relative!r}; "
                f"files: {sorted(self.manifest.files)}",
                name=self.name,
                version=self.version,
                file=relative,
            )
        return self.path / relative
