"""Publishing one version: stage, hash, fsync, then number and rename under the lock.

The slow part (copying and hashing megabytes) happens outside the lock in a
private staging folder, so concurrent publishers overlap. Only the cheap part
is serialised: pick the next number, record it in ``last_version``, write
the manifest, ``os.rename`` the staging folder to ``versions/<N>``. A
version is visible only after that rename, so a publisher killed at any
moment leaves nothing but a staging folder, which ``gc`` collects.
"""

from __future__ import annotations

import functools
import os
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path, PurePosixPath
from typing import Any

from pydantic import ValidationError

from model_store._exceptions import PublishError
from model_store._fs import copy_and_hash, fsync_dir, locked, mkdir_durable
from model_store._layout import VERSIONS, next_version, raise_counter
from model_store._manifest import (
    MANIFEST,
    MANIFEST_DIGEST,
    RESERVED_FILES,
    FileEntry,
    Manifest,
    digest_line,
    utc_now,
)
from model_store._names import validate_relpath
from model_store._staging import STAGING, make_staging

Sources = Mapping[str, str | os.PathLike[str]] | str | os.PathLike[str]
PhaseHook = Callable[[str], None]


def collect_sources(name: str, files: Sources) -> dict[str, Path]:
    """Validate what is to be published: ``{path in the version: source file}``.

    ``files`` is either that mapping or a folder, published whole. Everything
    is checked before the first byte is copied.
    """
    if isinstance(files, Mapping):
        sources = {validate_relpath(rel): Path(src) for rel, src in files.items()}
    else:
        folder = Path(files)
        if not folder.is_dir():
            raise PublishError(f"{name}: {folder} is not a folder", name=name)
        sources = {}
        for top, dirs, names in os.walk(folder):
            for d in dirs:
                if (Path(top) / d).is_symlink():
                    raise PublishError(f"{name}: refusing symlinked folder {Path(top) / d}")
            for entry in names:
                path = Path(top) / entry
                sources[validate_relpath(path.relative_to(folder).as_posix())] = path
    if not sources:
        raise PublishError(f"{name}: nothing to publish", name=name)
    folders = {rel.rsplit("/", i)[0] for rel in sources for i in range(1, rel.count("/") + 1)}
    for rel, src in sorted(sources.items()):
        if rel in RESERVED_FILES:
            raise PublishError(f"{name}: {rel} is the store's own file name", name=name, file=rel)
        if rel in folders:
            raise PublishError(f"{name}: {rel} is both a file and a folder", name=name, file=rel)
        if not src.is_file():
            raise PublishError(f"{name}: {rel}: source {src} is not a file", name=name, file=rel)
    return dict(sorted(sources.items()))


def check_fields(name: str, fields: Mapping[str, Any]) -> None:
    """Validate the publisher's manifest fields before copying anything."""
    try:
        Manifest(name=name, version=1, created_at=utc_now(), files={}, **fields)
    except ValidationError as error:
        problems = "; ".join(
            f"{'.'.join(str(part) for part in e['loc'])}: {e['msg']}" for e in error.errors()
        )
        raise PublishError(f"{name}: invalid manifest fields: {problems}", name=name) from error


FileCopy = Callable[[str, Path], tuple[int, str]]
"""Write one file of the version (its path in the version, the new file) → (size, sha256)."""


def stage_files(
    staging: Path, files: list[str], copy: FileCopy, phase: PhaseHook
) -> dict[str, FileEntry]:
    """Write every file into ``staging`` with ``copy``, then fsync its folders, deepest first.

    The publisher copies local files; the verified cache (``_cache``) streams a
    remote version's files. Both then commit with ``install``.
    """
    entries: dict[str, FileEntry] = {}
    folders: set[PurePosixPath] = {PurePosixPath(".")}
    for rel in files:
        phase(f"copy:{rel}")
        parent = PurePosixPath(rel).parent
        if parent not in folders:
            (staging / parent).mkdir(parents=True, exist_ok=True)
            folders.update([parent, *parent.parents])
        size, sha256 = copy(rel, staging / rel)
        entries[rel] = FileEntry(size=size, sha256=sha256)
    phase("sync-folders")
    for folder in sorted(folders, key=lambda p: len(p.parts), reverse=True):
        fsync_dir(staging / folder)
    return entries


def install(root: Path, staging: Path, manifest: Manifest, phase: PhaseHook) -> None:
    """Write the manifest into ``staging`` and rename it to ``versions/<N>``: the commit.

    The caller holds the model's lock and has fsynced the files; after the
    rename (and the fsync of ``versions/``) the version is visible and whole.
    """
    data = manifest.to_json()
    for own, content in ((MANIFEST, data), (MANIFEST_DIGEST, digest_line(data))):
        with open(staging / own, "xb") as out:
            out.write(content)
            out.flush()
            os.fsync(out.fileno())
    fsync_dir(staging)
    phase(f"rename:{manifest.version}")
    versions = root / manifest.name / VERSIONS
    os.rename(staging, versions / str(manifest.version))
    fsync_dir(versions)
    fsync_dir(root / STAGING)


def publish(
    root: Path,
    name: str,
    sources: dict[str, Path],
    fields: Mapping[str, Any],
    phase: PhaseHook,
) -> Manifest:
    """Publish ``sources`` as the next version of ``name`` (both already validated)."""
    staging: Path | None = None

    def copy(rel: str, target: Path) -> tuple[int, str]:
        return copy_and_hash(sources[rel], target, functools.partial(phase, f"sync:{rel}"))

    try:
        staging = make_staging(root, "publish")
        entries = stage_files(staging, list(sources), copy, phase)
        model_dir = root / name
        mkdir_durable(model_dir / VERSIONS)
        phase("lock")
        with locked(model_dir):
            version = next_version(model_dir)
            phase(f"manifest:{version}")
            raise_counter(model_dir, version)
            manifest = Manifest(
                name=name, version=version, created_at=utc_now(), files=entries, **fields
            )
            install(root, staging, manifest, phase)
        phase(f"published:{version}")
        return manifest
    except OSError as error:
        raise PublishError(f"{name}: publishing failed: {error}", name=name) from error
    finally:
        if staging is not None and staging.exists():  # anything but a finished rename
            shutil.rmtree(staging, ignore_errors=True)
