"""Durable file operations: fsync, atomic replace, hashing copy, the model lock.

A rename is only durable once the folder that holds it is fsynced, and a file
is only durable once it is fsynced itself, so every helper here does both.
POSIX only (``fcntl``); the store is meant for a local filesystem, where
``flock`` and ``rename`` are atomic.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

CHUNK = 1 << 20
LOCK_FILE = ".lock"


def fsync_dir(path: Path) -> None:
    """Make the entries of ``path`` (creations, renames, removals) durable."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def mkdir_durable(path: Path) -> None:
    """Create ``path`` and its missing parents, fsyncing each parent that changed."""
    missing: list[Path] = []
    current = path
    while not current.exists():
        missing.append(current)
        current = current.parent
    for folder in reversed(missing):
        with contextlib.suppress(FileExistsError):
            folder.mkdir()
        fsync_dir(folder.parent)


def atomic_write(path: Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` so that readers see the old or the new file, never half.

    The temp name is fixed (``.<name>.tmp``): callers hold the model lock, so
    no two writers share it, and a crash's leftover is simply overwritten.
    """
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as out:
        out.write(data)
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, path)
    fsync_dir(path.parent)


def append_durable(path: Path, line: bytes) -> None:
    """Append one line and fsync; a torn last line is repaired by the reader."""
    created = not path.exists()
    with open(path, "ab") as out:
        out.write(line)
        out.flush()
        os.fsync(out.fileno())
    if created:
        fsync_dir(path.parent)


def copy_and_hash(
    source: Path, target: Path, before_sync: Callable[[], None] | None = None
) -> tuple[int, str]:
    """Copy ``source`` to the new file ``target``, hashing the bytes as they pass; fsync it.

    Returns ``(size, sha256)`` of what was written. ``target`` must not exist.
    ``before_sync`` is called between the last write and the fsync (a progress hook).
    """
    digest = hashlib.sha256()
    size = 0
    with open(source, "rb") as src, open(target, "xb") as dst:
        while chunk := src.read(CHUNK):
            digest.update(chunk)
            dst.write(chunk)
            size += len(chunk)
        dst.flush()
        if before_sync is not None:
            before_sync()
        os.fsync(dst.fileno())
    return size, digest.hexdigest()


def write_chunks(chunks: Iterable[bytes], target: Path) -> tuple[int, str]:
    """Write ``chunks`` to the new file ``target``, hashing them; fsync it. ``(size, sha256)``.

    One chunk at a time: a file of any size is never held whole in memory.
    """
    digest = hashlib.sha256()
    size = 0
    with open(target, "xb") as dst:
        for chunk in chunks:
            digest.update(chunk)
            dst.write(chunk)
            size += len(chunk)
        dst.flush()
        os.fsync(dst.fileno())
    return size, digest.hexdigest()


def file_chunks(path: Path) -> Iterator[bytes]:
    """A file's bytes, ``CHUNK`` at a time."""
    with open(path, "rb") as source:
        while chunk := source.read(CHUNK):
            yield chunk


def hash_file(path: Path) -> tuple[int, str]:
    """``(size, sha256)`` of a file, read in chunks."""
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as src:
        while chunk := src.read(CHUNK):
            digest.update(chunk)
            size += len(chunk)
    return size, digest.hexdigest()


@contextlib.contextmanager
def locked(folder: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``folder/.lock`` (one per model).

    ``flock`` is released by the kernel when the holder dies, so a killed
    process never leaves the model locked.
    """
    fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)
