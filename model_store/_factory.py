"""``open_store``: the backend a URL names — ``s3://bucket/prefix`` or a folder.

``GNET_STORE`` (else ``store/``) when no URL is given, exactly as the folder
store always defaulted. The S3 backend is imported only when asked for, so a
folder store never loads boto3.
"""

from __future__ import annotations

import os

from model_store._exceptions import InvalidNameError
from model_store._protocol import Store
from model_store._store import ModelStore

S3_SCHEME = "s3://"


def default_store_url() -> str:
    """``$GNET_STORE``, else ``store`` (a folder relative to the current one)."""
    return os.environ.get("GNET_STORE") or "store"


def open_store(location: str | os.PathLike[str] | None = None) -> Store:
    """The store at ``location`` (default ``$GNET_STORE``, else ``store/``)."""
    text = os.fspath(location) if location is not None else default_store_url()
    if text.startswith(S3_SCHEME):
        from model_store._s3_store import S3Store

        return S3Store.from_url(text)
    if "://" in text:
        raise InvalidNameError(
            f"unsupported store URL {text!r}: use s3://bucket/prefix or a folder path"
        )
    return ModelStore(text)
