"""Publishing to object storage: claim a number, upload every file, the manifest last.

There is no rename in S3, so the order of writes is the protocol:

1. **claim** ``<name>/claims/<N>`` with ``If-None-Match: *`` (N = one more
   than the highest claim; a lost race tries N+1). The claim names its owner
   (``publish.<host>.<pid>.<start>.<random>``, as the folder store's staging
   folders do), so numbers are distinct and, claims never being deleted,
   never reused.
2. **upload** every file to ``<name>/versions/<N>/…``, hashing as it goes
   (multipart, one part in memory at a time, for files over one part).
3. **commit**: ``manifest.sha256``, then ``manifest.json`` (sizes and sha256
   of every file), both ``If-None-Match: *``. A version exists exactly when
   the key ``<name>/versions/<N>/manifest.json`` does; a publisher killed
   before that leaves no visible version, only objects that ``gc`` removes
   once their claim's owner is dead.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import time
from collections.abc import Callable, Mapping
from datetime import timedelta
from pathlib import Path
from typing import Any

from model_store._exceptions import PublishError
from model_store._manifest import (
    MANIFEST,
    MANIFEST_DIGEST,
    FileEntry,
    Manifest,
    digest_line,
    utc_now,
)
from model_store._s3_objects import Objects, PreconditionFailed
from model_store._staging import GcReport, host_tag, owner_alive, process_start

_CANONICAL = re.compile(r"[1-9][0-9]*")
MAX_CLAIM_TRIES = 1000


def owner_tag(kind: str) -> str:
    pid = os.getpid()
    return f"{kind}.{host_tag()}.{pid}.{process_start(pid)}.{secrets.token_hex(6)}"


def claimed(objects: Objects, name: str) -> list[int]:
    """Every number ever claimed for ``name`` (exact canonical keys only), ascending."""
    return sorted(int(k) for k in objects.list(f"{name}/claims/") if _CANONICAL.fullmatch(k))


def claim_body(owner: str) -> bytes:
    return json.dumps({"owner": owner, "time": time.time()}).encode()


def claim(objects: Objects, name: str, owner: str) -> int:
    """Take the next free version number with a create-only write."""
    version = (max(claimed(objects, name), default=0)) + 1
    for _ in range(MAX_CLAIM_TRIES):
        try:
            objects.put(f"{name}/claims/{version}", claim_body(owner), create=True)
            return version
        except PreconditionFailed:
            version += 1  # someone else has it: the next one
    raise PublishError(f"{name}: no free version number after {MAX_CLAIM_TRIES} tries", name=name)


def publish(
    objects: Objects,
    name: str,
    sources: dict[str, Path],
    fields: Mapping[str, Any],
    phase: Callable[[str], None],
) -> Manifest:
    """Publish ``sources`` as the next version of ``name`` (both already validated)."""
    phase("lock")
    version = claim(objects, name, owner_tag("publish"))
    phase(f"claimed:{version}")
    base = f"{name}/versions/{version}/"
    entries: dict[str, FileEntry] = {}
    for rel, src in sources.items():
        phase(f"copy:{rel}")
        try:  # streamed, a part at a time, hashed as it is sent
            size, sha256 = objects.upload(base + rel, src)
        except OSError as error:
            raise PublishError(f"{name}: {rel}: cannot read {src}: {error}", name=name) from error
        entries[rel] = FileEntry(size=size, sha256=sha256)
    manifest = Manifest(name=name, version=version, created_at=utc_now(), files=entries, **fields)
    data = manifest.to_json()
    phase(f"manifest:{version}")
    try:
        objects.put(base + MANIFEST_DIGEST, digest_line(data), create=True)
        phase(f"rename:{version}")  # the commit point, as the folder store's rename
        objects.put(base + MANIFEST, data, create=True)
    except PreconditionFailed as error:  # only if someone wrote into our claimed number
        raise PublishError(f"{name}:{version}: already committed by another writer") from error
    phase(f"published:{version}")
    return manifest


def collect(objects: Objects, models: list[str], older_than: timedelta) -> GcReport:
    """Remove the uploads of dead publishers (and unfinished deletes): claims without manifest."""
    report = GcReport()
    now = time.time()
    for name in models:
        for version in claimed(objects, name):
            base = f"{name}/versions/{version}/"
            keys = objects.list(base)
            if not keys or MANIFEST in keys:
                continue  # nothing left over, or a published version
            label = f"{name}/{version}"
            found = objects.get(f"{name}/claims/{version}")
            body = json.loads(found.data) if found else {}
            if now - float(body.get("time", 0)) < older_than.total_seconds():
                report.kept_recent.append(label)
            elif owner_alive(str(body.get("owner", ""))):
                report.kept_alive.append(label)
            else:
                for key in keys:
                    objects.delete(base + key)
                (report.failed if objects.list(base) else report.removed).append(label)
    return report
