"""``copy_version``: one version of a store published again into another store (or itself).

What a fleet's bucket is filled from a trained folder store with, what the
replica tests and benchmarks seed SeaweedFS with, and what a re-publish is.
The files stream out of the source through ``read_chunks`` (hashed against
the source's manifest as they pass) into a private temporary folder, and are
published from there only once every one arrived whole: a copy never
publishes bytes the source's manifest does not vouch for, and never holds a
file whole in memory. The destination numbers the version as any publish
does (its next number), and the manifest keeps every field of the source's
but its number and time.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

from model_store._exceptions import IntegrityError
from model_store._fs import write_chunks
from model_store._manifest import Manifest
from model_store._protocol import Store


def copy_version(
    source: Store,
    destination: Store,
    name: str,
    version: int,
    *,
    on_phase: Callable[[str], None] | None = None,
) -> Manifest:
    """Publish ``name:version`` of ``source`` as the next version of ``name`` in ``destination``."""
    found = source.resolve(name, version, verify=False)  # the manifest; files hashed below
    m = found.manifest
    with tempfile.TemporaryDirectory(prefix="gnet-copy-") as folder:
        files: dict[str, Path] = {}
        for relative in sorted(m.files):
            target = Path(folder, "files", relative)
            target.parent.mkdir(parents=True, exist_ok=True)
            write_chunks(source.read_chunks(found, relative), target)
            files[relative] = target
        published = destination.publish(
            name,
            files,
            training=m.training,
            data_fingerprint=m.data_fingerprint,
            input_spec=m.input_spec,
            classes=m.classes,
            metrics=m.metrics,
            onnx=m.onnx,
            git_commit=m.git_commit,
            family=m.family,
            on_phase=on_phase,
        )
    if published.files != m.files:  # pragma: no cover - the temporary files changed under us
        raise IntegrityError(
            f"{name}:{published.version} in {destination.url} differs from {name}:{version}",
            name=name,
            version=published.version,
        )
    return published
