"""The part of the store every operation shares: the root folder and path look-ups.

Look-ups validate the name first and raise a ``NotFoundError`` that lists
what does exist, so a typo is answered with the right spelling.
"""

from __future__ import annotations

import os
from pathlib import Path

from model_store._exceptions import InvalidNameError, ModelNotFoundError, VersionNotFoundError
from model_store._layout import VERSIONS, default_store_root, list_versions
from model_store._names import validate_name


class StoreBase:
    """The store's root folder and how names map to folders under it."""

    def __init__(self, root: str | os.PathLike[str] | None = None) -> None:
        self.root = Path(root if root is not None else default_store_root()).absolute()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.root)!r})"

    @property
    def url(self) -> str:
        """Where the store is, as given to ``open_store`` (here: the folder)."""
        return str(self.root)

    def exists(self) -> bool:
        """Whether the store's folder exists (a missing one reads as empty)."""
        return self.root.is_dir()

    @property
    def offline(self) -> str | None:
        """A folder store answers from itself: never offline."""
        return None

    def models(self) -> list[str]:
        """Names of the models in the store, sorted."""
        try:
            entries = list(self.root.iterdir())
        except FileNotFoundError:
            return []
        found = []
        for entry in entries:
            try:
                validate_name(entry.name)
            except InvalidNameError:
                continue
            if (entry / VERSIONS).is_dir():
                found.append(entry.name)
        return sorted(found)

    def versions(self, name: str) -> list[int]:
        """The visible versions of ``name``, ascending (raises if there is no such model)."""
        return list_versions(self._model_dir(name))

    def _model_dir(self, name: str) -> Path:
        model_dir = self.root / validate_name(name)
        if not (model_dir / VERSIONS).is_dir():
            raise ModelNotFoundError(
                f"no model {name!r} in store {self.root}; models: {self.models()}", name=name
            )
        return model_dir

    def _version_dir(self, name: str, version: int) -> Path:
        folder = self._model_dir(name) / VERSIONS / str(version)
        if not folder.is_dir():
            raise VersionNotFoundError(
                f"model {name} has no version {version}; versions: {self.versions(name)}",
                name=name,
                version=version,
            )
        return folder
