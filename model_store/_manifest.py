"""The manifest: what a published version is, in one JSON file beside its files.

The store's own fields are typed strictly and unknown keys are refused, so a
typo or a manifest from a newer store fails loudly instead of being half read.
The dicts that belong to the training side (``training``, ``metrics``,
``input_spec``, ``onnx``) stay free: the store records them, it does not
interpret them.

``manifest.json`` itself cannot list its own checksum, so its sha256 is kept
in the sibling ``manifest.sha256`` (``sha256sum`` format, so ``sha256sum -c``
works too). Both are written before the version becomes visible.
"""

from __future__ import annotations

import hashlib
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    AwareDatetime,
    BaseModel,
    ConfigDict,
    Field,
    PositiveInt,
    field_validator,
)

from model_store._names import validate_name, validate_relpath

MANIFEST = "manifest.json"
MANIFEST_DIGEST = "manifest.sha256"
RESERVED_FILES = frozenset({MANIFEST, MANIFEST_DIGEST})
"""Top-level names of a version folder that a publisher cannot use."""

ModelName = Annotated[str, AfterValidator(validate_name)]
Sha256 = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]


def to_utc(value: datetime) -> datetime:
    """Aware datetimes only; normalised to UTC so that they compare and print alike."""
    if value.tzinfo is None:
        raise ValueError(f"naive datetime {value.isoformat()}: give a timezone (e.g. UTC)")
    return value.astimezone(UTC)


UtcDatetime = Annotated[AwareDatetime, AfterValidator(to_utc)]


class FileEntry(BaseModel):
    """Size and sha256 of one file, as copied in by the publisher."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    size: Annotated[int, Field(ge=0)]
    sha256: Sha256


class Manifest(BaseModel):
    """Everything serving needs to know about one published version.

    The publisher supplies everything but ``name``, ``version``,
    ``created_at`` and ``files``, which the store fills in.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    manifest_version: Literal[1] = 1
    name: ModelName
    version: PositiveInt
    created_at: UtcDatetime
    git_commit: str | None = None
    family: str = Field(
        default="gnet",
        pattern=r"^[a-z][a-z0-9_]{0,31}$",
        description="Which kind of model this is (the service picks its predictor by it).",
    )
    training: dict[str, Any]
    data_fingerprint: str
    metrics: dict[str, Any] = Field(default_factory=dict)
    input_spec: dict[str, Any]
    classes: dict[str, list[str]]
    onnx: dict[str, Any] = Field(default_factory=dict)
    files: dict[str, FileEntry]

    @field_validator("files")
    @classmethod
    def _safe_paths(cls, files: dict[str, FileEntry]) -> dict[str, FileEntry]:
        for path in files:
            validate_relpath(path)
            if path in RESERVED_FILES:
                raise ValueError(f"{path} is the store's own file and cannot be listed")
        return files

    def to_json(self) -> bytes:
        return (self.model_dump_json(indent=2) + "\n").encode()

    @property
    def total_size(self) -> int:
        return sum(entry.size for entry in self.files.values())


def digest_line(manifest_bytes: bytes) -> bytes:
    """The content of ``manifest.sha256`` for these manifest bytes."""
    return f"{hashlib.sha256(manifest_bytes).hexdigest()}  {MANIFEST}\n".encode()


def parse_digest(content: bytes) -> str | None:
    """The hex digest recorded in a ``manifest.sha256`` file, or None if malformed."""
    text = content.decode(errors="replace").strip()
    digest, _, filename = text.partition("  ")
    if filename != MANIFEST or len(digest) != 64:
        return None
    return digest


def utc_now() -> datetime:
    return datetime.now(UTC)
