"""Checking a version against its manifest, file by file, whatever the backend.

A version is sound when ``manifest.json`` matches the digest in
``manifest.sha256``, parses, names this model and version, and the folder
holds exactly the files it lists with their sizes and sha256. Every problem
is collected (not just the first) so that one ``gnet store verify`` run shows
all the damage; ``raise_for_problems`` turns the first into an exception.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol

from pydantic import ValidationError

from model_store._exceptions import (
    ChecksumMismatchError,
    CorruptManifestError,
    IntegrityError,
    MissingFileError,
    UnexpectedFileError,
)
from model_store._fs import hash_file
from model_store._manifest import MANIFEST, MANIFEST_DIGEST, RESERVED_FILES, Manifest, parse_digest

ProblemKind = Literal["checksum", "size", "missing", "unexpected", "manifest"]
_ERRORS: dict[ProblemKind, type[IntegrityError]] = {
    "checksum": ChecksumMismatchError,
    "size": ChecksumMismatchError,
    "missing": MissingFileError,
    "unexpected": UnexpectedFileError,
    "manifest": CorruptManifestError,
}


@dataclass(frozen=True)
class Problem:
    kind: ProblemKind
    file: str
    detail: str


@dataclass
class VerifyReport:
    """The outcome of checking one version: ``ok`` when there is no problem."""

    name: str
    version: int
    checked: int = 0
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def describe(self, problem: Problem) -> str:
        return f"{self.name}:{self.version}: {problem.file}: {problem.detail}"

    def raise_for_problems(self) -> None:
        """Raise the ``IntegrityError`` subclass of the first problem, naming its file."""
        if self.ok:
            return
        first = self.problems[0]
        more = f" (and {len(self.problems) - 1} more)" if len(self.problems) > 1 else ""
        raise _ERRORS[first.kind](
            self.describe(first) + more, name=self.name, version=self.version, file=first.file
        )

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "version": self.version,
            "ok": self.ok,
            "checked": self.checked,
            "problems": [
                {"kind": p.kind, "file": p.file, "detail": p.detail} for p in self.problems
            ],
        }


class VersionReader(Protocol):
    """How a backend shows one version to the checks: its objects, listed and hashed."""

    def read(self, relative: str) -> bytes | None:
        """The whole content of a small file (the manifest), None when it does not exist."""

    def listing(self) -> dict[str, bool]:
        """Every entry of the version → whether it is a regular file (not a link)."""

    def hash(self, relative: str) -> tuple[int, str]:
        """``(size, sha256)`` of one file, hashed as it is read."""


class FolderReader:
    """A version folder on a POSIX filesystem."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def read(self, relative: str) -> bytes | None:
        try:
            return (self.folder / relative).read_bytes()
        except FileNotFoundError:
            return None

    def listing(self) -> dict[str, bool]:
        found: dict[str, bool] = {}
        for top, dirs, files in os.walk(self.folder):
            rel = Path(top).relative_to(self.folder)
            for entry in [*files, *(d for d in dirs if (Path(top) / d).is_symlink())]:
                path = Path(top) / entry
                found[(rel / entry).as_posix()] = path.is_file() and not path.is_symlink()
        return found

    def hash(self, relative: str) -> tuple[int, str]:
        return hash_file(self.folder / relative)


def read_manifest(
    reader: VersionReader, name: str, version: int
) -> tuple[Manifest | None, list[Problem]]:
    """Parse ``manifest.json`` and check it against ``manifest.sha256`` and its location."""
    problems: list[Problem] = []
    raw = reader.read(MANIFEST)
    if raw is None:
        return None, [Problem("missing", MANIFEST, "manifest.json is missing")]
    digest = reader.read(MANIFEST_DIGEST)
    if digest is None:
        problems.append(Problem("missing", MANIFEST_DIGEST, "the manifest's checksum is missing"))
    else:
        recorded = parse_digest(digest)
        if recorded is None:
            problems.append(Problem("manifest", MANIFEST_DIGEST, "malformed checksum line"))
        else:
            actual = hashlib.sha256(raw).hexdigest()
            if actual != recorded:
                problems.append(
                    Problem(
                        "checksum", MANIFEST, f"sha256 {actual}, {MANIFEST_DIGEST} says {recorded}"
                    )
                )
    try:
        manifest = Manifest.model_validate_json(raw)
    except ValidationError as error:
        problems.append(
            Problem("manifest", MANIFEST, f"does not parse: {error.errors()[0]['msg']}")
        )
        return None, problems
    if (manifest.name, manifest.version) != (name, version):
        problems.append(
            Problem("manifest", MANIFEST, f"describes {manifest.name}:{manifest.version}")
        )
    return manifest, problems


def verify_version(
    reader: VersionReader, name: str, version: int
) -> tuple[VerifyReport, Manifest | None]:
    """Recompute every file's size and sha256; report missing, changed and extra files."""
    report = VerifyReport(name, version)
    manifest, report.problems = read_manifest(reader, name, version)
    present = reader.listing()
    listed = manifest.files if manifest else {}
    for rel, entry in sorted(listed.items()):
        regular = present.get(rel)
        if regular is None:
            report.problems.append(Problem("missing", rel, "listed in the manifest but missing"))
            continue
        if not regular:
            report.problems.append(Problem("unexpected", rel, "not a regular file"))
            continue
        size, sha256 = reader.hash(rel)
        report.checked += 1
        if size != entry.size:
            report.problems.append(
                Problem("size", rel, f"{size} bytes, manifest says {entry.size}")
            )
        elif sha256 != entry.sha256:
            report.problems.append(
                Problem("checksum", rel, f"sha256 {sha256}, manifest says {entry.sha256}")
            )
    if manifest is not None:
        for rel in sorted(set(present) - set(listed) - RESERVED_FILES):
            report.problems.append(Problem("unexpected", rel, "not listed in the manifest"))
    return report, manifest
