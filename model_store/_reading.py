"""Reading one file of a version while hashing it: what serving loads is what was verified.

Both backends hand their bytes over in chunks (a file read, an HTTP body), and
the digest is taken from the very bytes that are returned, so a file that
changed after ``verify`` (or an object rewritten behind the store's back)
is refused at the moment it is read, not trusted on an earlier check.

``verified_chunks`` passes the chunks on as they come (a large file is never
held whole) and raises after the last one if size or sha256 differ: a
consumer writes them somewhere provisional (a staging folder) and keeps the
result only once the iteration ended without an error. ``read_verified``
joins them, for the small files serving loads into memory anyway.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Iterator

from model_store._exceptions import ChecksumMismatchError
from model_store._manifest import FileEntry


def verified_chunks(
    chunks: Iterable[bytes], name: str, version: int, relative: str, entry: FileEntry
) -> Iterator[bytes]:
    """``chunks`` passed on; ``ChecksumMismatchError`` at the end unless they match ``entry``."""
    digest = hashlib.sha256()
    size = 0
    where = f"{name}:{version}: {relative}"
    for chunk in chunks:
        size += len(chunk)
        if size > entry.size:  # stop early: a larger file cannot match
            raise ChecksumMismatchError(
                f"{where}: read more than the {entry.size} bytes the manifest says",
                name=name,
                version=version,
                file=relative,
            )
        digest.update(chunk)
        yield chunk
    if size != entry.size:
        raise ChecksumMismatchError(
            f"{where}: read {size} bytes, manifest says {entry.size}",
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


def read_verified(
    chunks: Iterable[bytes], name: str, version: int, relative: str, entry: FileEntry
) -> bytes:
    """Join ``chunks``, refusing them unless size and sha256 match the manifest's ``entry``."""
    return b"".join(verified_chunks(chunks, name, version, relative, entry))
