"""Reading one file of a version while hashing it: what serving loads is what was verified.

Both backends hand their bytes over in chunks (a file read, an HTTP body), and
the digest is taken from the very bytes that are returned, so a file that
changed after ``verify`` (or an object rewritten behind the store's back)
is refused at the moment it is read, not trusted on an earlier check.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable

from model_store._exceptions import ChecksumMismatchError
from model_store._manifest import FileEntry


def read_verified(
    chunks: Iterable[bytes], name: str, version: int, relative: str, entry: FileEntry
) -> bytes:
    """Join ``chunks``, refusing them unless size and sha256 match the manifest's ``entry``."""
    digest = hashlib.sha256()
    parts: list[bytes] = []
    size = 0
    for chunk in chunks:
        size += len(chunk)
        if size > entry.size:  # stop early: a larger file cannot match
            break
        digest.update(chunk)
        parts.append(chunk)
    where = f"{name}:{version}: {relative}"
    if size != entry.size:
        raise ChecksumMismatchError(
            f"{where}: read {'more than ' if size > entry.size else ''}{size} bytes, "
            f"manifest says {entry.size}",
            name=name,
            version=version,
            file=relative,
        )
    if digest.hexdigest() != entry.sha256:
        raise ChecksumMismatchError(
            f"{where}: sha256 {digest.hexdigest()} as read, manifest says {entry.sha256}",
            name=name,
            version=version,
            file=relative,
        )
    return b"".join(parts)
