"""A 200 MB artefact through every path of the store, in bounded memory, on both backends.

A separate process (so nothing else in the test session counts) publishes one
200 MB file, verifies it, loads it through the verified cache (a copy into a
cache folder, re-verified there) and copies it into another store with
``copy_version``; its peak resident set (``VmHWM``, the peak that ``ru_maxrss``
reports, without what it inherits across ``exec``) may exceed what it held
before the first byte moved by less than 64 MB. A path that read the file
whole (``read_bytes``, a single ``put_object`` of its bytes) would grow it by
200 MB at least. The file's size and sha256 are checked at every stop.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from model_store import StoreUnavailableError
from model_store._s3_objects import PART, Objects
from tests.store_backends import Backend, S3Backend
from tests.test_model_store import REPO, backend

__all__ = ["backend"]
SIZE = 200 * 10**6
GROWTH_LIMIT = 64 * 10**6

SCRIPT = r"""
import hashlib, json, os, sys
from pathlib import Path
from model_store import ModelStore, copy_version, open_store

url, work, size = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])

def status(field):  # bytes; VmHWM is the peak resident set of this program's own memory
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024

def peak():
    # not getrusage's ru_maxrss: after fork + exec it starts at the forking process's size
    # (pytest's, ~100 MB), which would hide the growth; VmHWM starts afresh at exec
    return status("VmHWM")

big = work / "run" / "weights.bin"
big.parent.mkdir(parents=True)
digest = hashlib.sha256()
with open(big, "wb") as out:  # a chunk at a time, distinct bytes (not all one pattern)
    for i in range(0, size, 1 << 20):
        chunk = hashlib.sha256(str(i).encode()).digest() * ((1 << 20) // 32)
        chunk = chunk[: min(1 << 20, size - i)]
        digest.update(chunk)
        out.write(chunk)
want = {"size": size, "sha256": digest.hexdigest()}

store = open_store(url)
store.models()  # clients made, modules loaded: the baseline is the idle process
before = status("VmRSS")
m = store.publish("big", big.parent, training={}, data_fingerprint="x",
                  input_spec={"window": 4}, classes={"recognition": ["a", "b"]})
sizes = {"published": m.files["weights.bin"].model_dump()}
report = store.verify("big", m.version)
assert report.ok and report.checked == 1, report.to_dict()
cached = open_store(url, cache_dir=work / "cache")
found = cached.load("big", m.version)
local = ModelStore(work / "cache").manifest("big", m.version)
sizes["cached"] = local.files["weights.bin"].model_dump()
copied = copy_version(store, ModelStore(work / "copy"), "big", m.version)
sizes["copied"] = copied.files["weights.bin"].model_dump()
print(json.dumps({"want": want, "sizes": sizes, "growth": peak() - before,
                  "cached_file": os.path.getsize(found.path / "weights.bin")}))
"""


@pytest.mark.slow
def test_a_200_mb_file_is_published_verified_cached_and_copied_in_bounded_memory(
    backend: Backend, tmp_path: Path
) -> None:
    store = backend.new("large")
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, store.url, str(tmp_path), str(SIZE)],
        env={**os.environ, "PYTHONPATH": str(REPO)},  # AWS_* included, for the S3 backend
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    result = json.loads(done.stdout.splitlines()[-1])
    for stop, entry in result["sizes"].items():
        assert entry == result["want"], stop
    assert result["cached_file"] == SIZE
    print(f"\n{backend.kind}: peak RSS {result['growth'] / 1e6:.1f} MB over the idle process")
    assert result["growth"] < GROWTH_LIMIT, f"peak RSS grew by {result['growth'] / 1e6:.1f} MB"


def test_a_multipart_upload_cut_short_is_aborted_and_publishes_nothing(
    seaweedfs: object, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = S3Backend().new("abort")
    payload = tmp_path / "run"
    payload.mkdir()
    (payload / "weights.bin").write_bytes(os.urandom(PART + PART // 2))  # two parts
    real = Objects._call

    def second_part_fails(self: Objects, relative: str, method: str, **kwargs: Any) -> Any:
        if method == "upload_part" and kwargs["PartNumber"] == 2:
            raise StoreUnavailableError(f"{relative}: connection reset (injected)")
        return real(self, relative, method, **kwargs)

    monkeypatch.setattr(Objects, "_call", second_part_fails)
    with pytest.raises(StoreUnavailableError, match="injected"):
        store.publish(
            "big", payload, training={}, data_fingerprint="x",
            input_spec={"window": 4}, classes={"recognition": ["a", "b"]},
        )  # fmt: skip
    monkeypatch.undo()
    assert store.versions("big") == []  # claimed, never committed: gc's to collect
    objects = store.objects
    pending = objects.client.list_multipart_uploads(Bucket=objects.bucket, Prefix=objects.prefix)
    assert pending.get("Uploads", []) == []  # the parts already sent were dropped
    assert "weights.bin" not in " ".join(objects.list(""))


def test_a_download_is_ranged_parts_of_one_and_the_same_object(
    seaweedfs: object, monkeypatch: pytest.MonkeyPatch
) -> None:
    objects = S3Backend().new("ranges").objects
    ranges: list[str] = []
    real = Objects._call

    def recording(self: Objects, relative: str, method: str, **kwargs: Any) -> Any:
        if method == "get_object":
            ranges.append(kwargs.get("Range", "whole"))
        return real(self, relative, method, **kwargs)

    monkeypatch.setattr(Objects, "_call", recording)
    for size, parts in ((0, 1), (10, 1), (PART, 1), (2 * PART, 2), (2 * PART + 1, 3)):
        data = os.urandom(size)
        objects.put(f"blob-{size}", data)
        ranges.clear()
        assert b"".join(objects.stream(f"blob-{size}")) == data, size
        assert ranges == [f"bytes={i * PART}-{(i + 1) * PART - 1}" for i in range(parts)], size
    # rewritten between two parts: refused, never half of each
    objects.put("moving", os.urandom(2 * PART))
    chunks = objects.stream("moving")
    next(chunks)
    objects.put("moving", os.urandom(2 * PART))
    with pytest.raises(StoreUnavailableError, match="rewritten while it was read"):
        list(chunks)
