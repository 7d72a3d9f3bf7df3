"""The versioned model store: the only contract between training and serving.

A store is a plain folder (``$GNET_STORE``, default ``store/``) or a bucket
(``s3://bucket/prefix``); ``open_store(url)`` returns either, behind one
protocol (``Store``), and ``open_store(url, cache_dir=…)`` either read through
a verified local cache (``CachingStore``: serves on while the bucket is down,
LRU-bounded by ``cache_max_mb``). ``copy_version`` publishes a version of one
store into another. Training
publishes a folder of files as the next version of a model; serving resolves
a version (by number, by alias such as ``production``, or ``latest``),
verifies every file against the manifest, and loads it. It imports only the
standard library and pydantic, so the service never pulls in torch.

::

    from model_store import ModelStore

    store = open_store()                                   # $GNET_STORE or store/; s3://…
    m = store.publish("maniac", run / "export", training=..., data_fingerprint=...,
                      input_spec=..., classes=..., metrics=..., onnx=...)
    store.promote("maniac", m.version, alias="production")
    found = store.load("maniac")                           # production, else latest
    onnx_bytes = store.read_bytes(found, "model.onnx")    # hashed as it is read
    copy_version(store, open_store("s3://bucket/models"), "maniac", m.version)

Guarantees: a version becomes visible by one atomic rename after its files
are fsynced, so a killed publisher never leaves a partial version;
concurrent publishers get distinct numbers (assigned under an ``flock``);
numbers are never reused, even after a delete; alias changes are atomic and
logged; names are validated before anything touches the disk.

Errors, one hierarchy (every message names the model, version, alias or file)::

    StoreError
     ├── InvalidNameError          (also ValueError) bad name, alias, tag, version, path
     ├── NotFoundError             (also LookupError)
     │    ├── ModelNotFoundError
     │    ├── VersionNotFoundError
     │    ├── AliasNotFoundError
     │    └── FileNotListedError   a path the manifest does not list
     ├── IntegrityError            a version differs from its manifest
     │    ├── ChecksumMismatchError   size or sha256 differs (manifest.json included)
     │    ├── MissingFileError
     │    ├── UnexpectedFileError
     │    └── CorruptManifestError    manifest does not parse or names another version
     ├── StoreUnavailableError     object store unreachable, bucket missing, access denied
     ├── ConflictError             an alias kept moving under a conditional write
     ├── AliasError                setting 'latest', nothing to roll back to
     ├── VersionInUseError         deleting an aliased version without force
     └── PublishError              bad input files, reserved names, I/O failure
"""

from model_store._aliases import default_who
from model_store._cache import CachingStore
from model_store._copy import copy_version
from model_store._exceptions import (
    AliasError,
    AliasNotFoundError,
    ChecksumMismatchError,
    ConflictError,
    CorruptManifestError,
    FileNotListedError,
    IntegrityError,
    InvalidNameError,
    MissingFileError,
    ModelNotFoundError,
    NotFoundError,
    PublishError,
    StoreError,
    StoreUnavailableError,
    UnexpectedFileError,
    VersionInUseError,
    VersionNotFoundError,
)
from model_store._factory import default_store_url, open_store
from model_store._history import AliasChange
from model_store._layout import default_store_root
from model_store._manifest import MANIFEST, MANIFEST_DIGEST, FileEntry, Manifest
from model_store._names import LATEST, PRODUCTION, Tag
from model_store._protocol import Store
from model_store._resolved import ResolvedVersion
from model_store._staging import GcReport
from model_store._store import ModelStore
from model_store._verify import Problem, VerifyReport

__all__ = [
    "LATEST",
    "MANIFEST",
    "MANIFEST_DIGEST",
    "PRODUCTION",
    "AliasChange",
    "AliasError",
    "AliasNotFoundError",
    "CachingStore",
    "ChecksumMismatchError",
    "ConflictError",
    "CorruptManifestError",
    "FileEntry",
    "FileNotListedError",
    "GcReport",
    "IntegrityError",
    "InvalidNameError",
    "Manifest",
    "MissingFileError",
    "ModelNotFoundError",
    "ModelStore",
    "NotFoundError",
    "Problem",
    "PublishError",
    "ResolvedVersion",
    "Store",
    "StoreError",
    "StoreUnavailableError",
    "Tag",
    "UnexpectedFileError",
    "VerifyReport",
    "VersionInUseError",
    "VersionNotFoundError",
    "copy_version",
    "default_store_root",
    "default_store_url",
    "default_who",
    "open_store",
]
