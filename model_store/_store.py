"""``ModelStore``: the one object training and serving use.

Every method validates its names first (nothing touches the disk before
that), reads without locking (a version appears by an atomic rename and
never changes, ``aliases.json`` is replaced atomically) and writes under the
model's ``flock``. Alias operations live in ``_aliases``, path look-ups in
``_base``.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterator, Mapping
from datetime import timedelta
from typing import Any

from model_store._aliases import AliasOps
from model_store._exceptions import (
    CorruptManifestError,
    InvalidNameError,
    MissingFileError,
    VersionInUseError,
)
from model_store._fs import file_chunks, fsync_dir, locked
from model_store._history import AliasChange
from model_store._layout import VERSIONS, raise_counter
from model_store._manifest import Manifest
from model_store._names import LATEST, PRODUCTION, validate_name, validate_version
from model_store._publish import Sources, check_fields, collect_sources
from model_store._publish import publish as _publish
from model_store._reading import verified_chunks
from model_store._resolved import ResolvedVersion
from model_store._staging import GcReport, collect, trash_path
from model_store._verify import FolderReader, VerifyReport, read_manifest, verify_version


class ModelStore(AliasOps):
    """A versioned model registry on a plain folder (see the package docstring)."""

    def resolve(
        self,
        name: str,
        version: int | None = None,
        alias: str | None = None,
        *,
        verify: bool = True,
    ) -> ResolvedVersion:
        """Find a version: by number, by alias, else ``production`` if set, else ``latest``.

        With ``verify`` (the default) every file is re-hashed and any mismatch,
        missing or extra file raises an ``IntegrityError`` naming the file.
        Without it, only the manifest is checked (against ``manifest.sha256``).
        """
        validate_name(name)
        if version is not None and alias is not None:
            raise InvalidNameError(f"{name}: give a version or an alias, not both", name=name)
        if version is None:
            if alias is None:
                alias = PRODUCTION if PRODUCTION in self.aliases(name) else LATEST
            version = self.version_of(name, alias)
        folder = self._version_dir(name, validate_version(version))
        if verify:
            report, manifest = verify_version(FolderReader(folder), name, version)
            report.raise_for_problems()
        else:
            manifest, problems = read_manifest(FolderReader(folder), name, version)
            VerifyReport(name, version, problems=problems).raise_for_problems()
        if manifest is None:  # pragma: no cover - a report without problems has a manifest
            raise CorruptManifestError(f"{name}:{version}: no manifest", name=name)
        return ResolvedVersion(manifest, str(folder), alias, path=folder)

    def load(
        self, name: str, version: int | None = None, alias: str | None = None
    ) -> ResolvedVersion:
        """``resolve`` with verification, whatever the caller passes: what serving calls."""
        return self.resolve(name, version, alias, verify=True)

    def manifest(self, name: str, version: int) -> Manifest:
        """The manifest of one version (manifest checked, files not re-hashed)."""
        return self.resolve(name, version, verify=False).manifest

    def verify(self, name: str, version: int) -> VerifyReport:
        """Re-hash every file of one version against its manifest; collect every problem."""
        validate_name(name)
        folder = self._version_dir(name, validate_version(version))
        return verify_version(FolderReader(folder), name, version)[0]

    def read_bytes(self, found: ResolvedVersion, relative: str) -> bytes:
        """One listed file of a resolved version, hashed as it is read (refused if it changed)."""
        return b"".join(self.read_chunks(found, relative))

    def read_chunks(self, found: ResolvedVersion, relative: str) -> Iterator[bytes]:
        """One listed file in chunks, hashed as they pass; raises after the last if it changed."""
        entry = found.entry(relative)
        path = self._version_dir(found.name, found.version) / relative
        try:
            yield from verified_chunks(
                file_chunks(path), found.name, found.version, relative, entry
            )
        except FileNotFoundError as error:
            raise MissingFileError(
                f"{found.name}:{found.version}: {relative}: listed in the manifest but missing",
                name=found.name,
                version=found.version,
                file=relative,
            ) from error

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
        """Publish ``files`` (``{path in version: source}`` or a folder) as the next version.

        The store fills ``name``, ``version``, ``created_at`` and ``files``.
        ``on_phase`` is called as each phase starts: ``copy:<file>`` (copy and
        hash), ``sync:<file>``, ``sync-folders``, ``lock``, ``manifest:<N>``,
        ``rename:<N>``, ``published:<N>`` (for progress output, and for tests
        that kill a publisher at a chosen point).
        """
        validate_name(name)
        fields: dict[str, Any] = {
            "training": dict(training),
            "data_fingerprint": data_fingerprint,
            "input_spec": dict(input_spec),
            "classes": dict(classes),
            "metrics": dict(metrics or {}),
            "onnx": dict(onnx or {}),
            "git_commit": git_commit,
            "family": family,
        }
        check_fields(name, fields)
        sources = collect_sources(name, files)
        return _publish(self.root, name, sources, fields, on_phase or (lambda _: None))

    def delete(
        self, name: str, version: int, *, force: bool = False, who: str | None = None
    ) -> list[AliasChange]:
        """Delete a version; refused while an alias points at it unless ``force``.

        With ``force`` those aliases are removed (and logged). Returns those changes.
        The folder is first renamed into the staging area, then removed, so a
        crash never leaves a half-deleted visible version.
        """
        validate_name(name)
        validate_version(version)
        model_dir = self._model_dir(name)
        with locked(model_dir):
            folder = self._version_dir(name, version)
            pointing = sorted(a for a, v in self._set_aliases(name).items() if v == version)
            if pointing and not force:
                raise VersionInUseError(
                    f"{name}:{version} is pointed at by alias {', '.join(pointing)}; "
                    "move the alias first, or delete with force to remove it too",
                    name=name,
                    version=version,
                )
            # aliases go first: a crash after this leaves an unaliased version, never an
            # alias pointing at nothing
            changes = [self._change(name, alias, None, who) for alias in pointing]
            raise_counter(model_dir, version)
            trash = trash_path(self.root)
            trash.parent.mkdir(exist_ok=True)
            os.rename(folder, trash)
            fsync_dir(model_dir / VERSIONS)
            fsync_dir(trash.parent)
        shutil.rmtree(trash, ignore_errors=True)
        return changes

    def gc(self, older_than: timedelta = timedelta(hours=1)) -> GcReport:
        """Remove staging folders older than ``older_than`` whose owner process is dead."""
        return collect(self.root, older_than)
