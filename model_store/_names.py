"""Names that become paths: model names, aliases, versions, file paths, tags.

Every name the store is given ends up as a folder or a file name, so each is
checked against a strict pattern before anything touches the disk: no path
separators, no ``..``, no leading dot (``.staging`` and ``.lock`` are the
store's own), at most 128 characters. The same rules back ``Tag.parse``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import PurePosixPath

from model_store._exceptions import InvalidNameError

MAX_NAME_LENGTH = 128
LATEST = "latest"
"""The computed alias: the highest version. It can be read but never set."""
PRODUCTION = "production"
"""The alias ``resolve`` uses when given neither a version nor an alias."""

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
_DIGITS = re.compile(r"[0-9]+")
_RULES = "letters, digits, '-', '_' and '.', starting with a letter or digit, no '..'"


def _check(value: object, what: str) -> str:
    if not isinstance(value, str):
        raise InvalidNameError(f"invalid {what} {value!r}: must be a string")
    if not value:
        raise InvalidNameError(f"invalid {what} '': must not be empty ({_RULES})")
    if len(value) > MAX_NAME_LENGTH:
        raise InvalidNameError(
            f"invalid {what} {value[:20]!r}…: {len(value)} characters, at most {MAX_NAME_LENGTH}"
        )
    if not _NAME.fullmatch(value) or ".." in value:
        raise InvalidNameError(f"invalid {what} {value!r}: use {_RULES}")
    return value


def validate_name(name: object) -> str:
    """Return ``name`` if it is a valid model name, else raise ``InvalidNameError``."""
    return _check(name, "model name")


def validate_alias(alias: object) -> str:
    """Return ``alias`` if valid. All-digit aliases are refused: ``maniac:3`` is a version."""
    checked = _check(alias, "alias")
    if _DIGITS.fullmatch(checked):
        raise InvalidNameError(f"invalid alias {checked!r}: an alias cannot be all digits")
    return checked


def validate_version(version: object) -> int:
    """Return ``version`` if it is a positive int (bools are refused)."""
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise InvalidNameError(f"invalid version {version!r}: must be a positive integer")
    return version


def validate_relpath(path: object) -> str:
    """Return a file path inside a version if it is relative, POSIX and stays inside.

    Folders are allowed (``report/metrics.json``); absolute paths, backslashes,
    empty, ``.`` and ``..`` parts are not.
    """
    if not isinstance(path, str) or not path:
        raise InvalidNameError(f"invalid file path {path!r}: must be a non-empty string")
    parts = path.split("/")
    if (
        path.startswith("/")
        or "\\" in path
        or "\x00" in path
        or any(part in ("", ".", "..") for part in parts)
        or PurePosixPath(path).as_posix() != path
    ):
        raise InvalidNameError(
            f"invalid file path {path!r}: must be relative, '/'-separated, without '.' or '..'"
        )
    return path


@dataclass(frozen=True)
class Tag:
    """``name``, ``name:<version>`` or ``name:<alias>``, validated.

    ``Tag.parse("maniac:3")`` → version 3, ``Tag.parse("maniac:production")``
    → alias, ``Tag.parse("maniac")`` → neither (the store then picks
    ``production`` if set, else ``latest``).
    """

    name: str
    version: int | None = None
    alias: str | None = None

    def __post_init__(self) -> None:
        validate_name(self.name)
        if self.version is not None and self.alias is not None:
            raise InvalidNameError(f"tag of {self.name!r}: give a version or an alias, not both")
        if self.version is not None:
            validate_version(self.version)
        if self.alias is not None:
            validate_alias(self.alias)

    @classmethod
    def parse(cls, text: str) -> Tag:
        if not isinstance(text, str):
            raise InvalidNameError(f"invalid tag {text!r}: must be a string")
        name, sep, ref = text.partition(":")
        if not sep:
            return cls(validate_name(name))
        if not ref:
            raise InvalidNameError(f"invalid tag {text!r}: nothing after ':'")
        if _DIGITS.fullmatch(ref):
            return cls(validate_name(name), version=validate_version(int(ref)))
        return cls(validate_name(name), alias=validate_alias(ref))

    def __str__(self) -> str:
        if self.version is not None:
            return f"{self.name}:{self.version}"
        if self.alias is not None:
            return f"{self.name}:{self.alias}"
        return self.name
