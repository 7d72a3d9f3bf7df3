"""Every error the store raises, one hierarchy (drawn in the package docstring).

Callers catch the level they care about: serving catches ``NotFoundError`` to
answer 404 and ``IntegrityError`` to refuse a corrupted model, the CLI catches
``StoreError`` and prints one line. Each error keeps what it is about
(``name``, ``version``, ``alias``, ``file``) as attributes, and its message
names them, so a log line alone says which file of which version went wrong.
"""

from __future__ import annotations


class StoreError(Exception):
    """Base of every error raised by the model store."""

    def __init__(
        self,
        message: str,
        *,
        name: str | None = None,
        version: int | None = None,
        alias: str | None = None,
        file: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.name = name
        self.version = version
        self.alias = alias
        self.file = file

    def __str__(self) -> str:
        return self.message


class InvalidNameError(StoreError, ValueError):
    """A model name, alias, tag, version or file path that the store refuses.

    Raised before anything touches the disk. It is also a ``ValueError`` so
    that pydantic validators turn it into an ordinary validation error.
    """


class NotFoundError(StoreError, LookupError):
    """Something that was asked for does not exist."""


class ModelNotFoundError(NotFoundError):
    """No model of that name in the store."""


class VersionNotFoundError(NotFoundError):
    """The model exists but not that version (or it has no version at all)."""


class AliasNotFoundError(NotFoundError):
    """The model has no alias of that name (or it has never been set)."""


class FileNotListedError(NotFoundError):
    """A path that the version's manifest does not list was asked for."""


class IntegrityError(StoreError):
    """A published version differs from its manifest: never serve it."""


class ChecksumMismatchError(IntegrityError):
    """A file's size or sha256 is not the one recorded (includes manifest.json)."""


class MissingFileError(IntegrityError):
    """A file listed in the manifest (or the manifest itself) is gone."""


class UnexpectedFileError(IntegrityError):
    """A file in the version folder that the manifest does not list."""


class CorruptManifestError(IntegrityError):
    """manifest.json does not parse, or names another model or version."""


class AliasError(StoreError):
    """An alias change that is refused: ``latest``, or no earlier version to roll back to."""


class VersionInUseError(StoreError):
    """Deleting a version an alias points at, without ``force``."""


class StoreUnavailableError(StoreError):
    """The store cannot be reached or read (object storage down, bucket missing, no access)."""


class ConflictError(StoreError):
    """A conditional write lost its race too many times (another writer kept moving it)."""


class PublishError(StoreError):
    """Publishing failed: bad input files, a reserved file name, or an I/O error."""
