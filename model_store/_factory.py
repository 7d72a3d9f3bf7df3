"""``open_store``: the backend a URL names — ``s3://bucket/prefix`` or a folder — and,
with a cache folder, that backend read through the verified cache.

``GNET_STORE`` (else ``store/``) when no URL is given, exactly as the folder
store always defaulted. The S3 backend is imported only when asked for, so a
folder store never loads boto3.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable

from model_store._cache import CachingStore
from model_store._exceptions import InvalidNameError
from model_store._protocol import Store
from model_store._store import ModelStore

S3_SCHEME = "s3://"


def default_store_url() -> str:
    """``$GNET_STORE``, else ``store`` (a folder relative to the current one)."""
    return os.environ.get("GNET_STORE") or "store"


def open_store(
    location: str | os.PathLike[str] | None = None,
    *,
    cache_dir: str | os.PathLike[str] | None = None,
    cache_max_mb: float | None = None,
    pinned: Callable[[], Iterable[tuple[str, int]]] | None = None,
) -> Store:
    """The store at ``location`` (default ``$GNET_STORE``, else ``store/``).

    With ``cache_dir``, a ``CachingStore`` over it: every version is copied,
    verified and loaded from that folder, which keeps serving while the
    source is down. ``cache_max_mb`` bounds the folder (least recently used
    first; never a version an alias names or ``pinned()`` returns).
    """
    text = os.fspath(location) if location is not None else default_store_url()
    store: Store
    if text.startswith(S3_SCHEME):
        from model_store._s3_store import S3Store

        store = S3Store.from_url(text)
    elif "://" in text:
        raise InvalidNameError(
            f"unsupported store URL {text!r}: use s3://bucket/prefix or a folder path"
        )
    else:
        store = ModelStore(text)
    if cache_dir is None:
        return store
    max_bytes = (
        None if cache_max_mb is None else int(cache_max_mb * 10**6)
    )  # MB as the README counts them
    return CachingStore(store, os.fspath(cache_dir), max_bytes=max_bytes, pinned=pinned)
