"""The store across processes: concurrent publishers, SIGKILL mid-publish, gc of the dead.

Every test runs on both backends (a folder, and a bucket of the session's
real SeaweedFS server). Each publisher is a separate ``python -c`` process
that reports every publish phase on stdout (through ``publish(on_phase=…)``)
and can be told to hold at a phase until released or killed, so tests can
line processes up at the lock or kill them at a chosen point as well as at
random moments.
"""

from __future__ import annotations

import json
import os
import queue
import random
import subprocess
import sys
import threading
import time
from collections import Counter
from datetime import timedelta
from pathlib import Path

import pytest

from model_store import Store, VersionNotFoundError
from tests.store_backends import Backend
from tests.test_model_store import REPO, backend, make_payload, sha256

__all__ = ["backend"]  # the fixture, parametrized over the folder and S3 backends

PUBLISHER = r"""
import sys
from pathlib import Path
from model_store import open_store

root, source, ident, hold_at = sys.argv[1:5]

def phase(name):
    print(name, flush=True)
    if hold_at and name.startswith(hold_at):
        sys.stdin.readline()

store = open_store(root)  # the S3 client is made here, before the clock starts
print("ready", flush=True)
sys.stdin.readline()
manifest = store.publish(
    "maniac", Path(source), training={"publisher": ident}, data_fingerprint=ident,
    input_spec={"window": 4}, classes={"recognition": ["a", "b"]}, on_phase=phase,
)
print(f"done:{manifest.version}", flush=True)
"""

TIMEOUT = 60.0


class Publisher:
    """One publishing process; its stdout lines arrive on a queue (so reads can time out)."""

    def __init__(self, store: Store, source: Path, ident: str, hold_at: str = "") -> None:
        env = {**os.environ, "PYTHONPATH": str(REPO)}  # AWS_* included, for the S3 backend
        self.proc = subprocess.Popen(
            [sys.executable, "-c", PUBLISHER, store.url, str(source), ident, hold_at],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=REPO,
            env=env,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self.pump = threading.Thread(target=self._pump, daemon=True)
        self.pump.start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.strip())

    def wait_for(self, prefix: str) -> str:
        while True:
            line = self.lines.get(timeout=TIMEOUT)
            self.seen.append(line)
            if line.startswith(prefix):
                return line

    def go(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write("\n")
        self.proc.stdin.flush()

    def _close(self) -> None:
        """Reap the process (no zombie left to look alive) and drain its output."""
        self.proc.wait(timeout=TIMEOUT)
        self.pump.join(timeout=TIMEOUT)
        for stream in (self.proc.stdin, self.proc.stdout):
            if stream is not None:
                stream.close()
        while not self.lines.empty():
            self.seen.append(self.lines.get())

    def finish(self) -> int:
        """Wait for a clean exit; the version it published."""
        assert self.proc.wait(timeout=TIMEOUT) == 0
        self._close()
        done = [line for line in self.seen if line.startswith("done:")]
        assert len(done) == 1, self.seen
        return int(done[0].split(":")[1])

    def kill(self) -> str:
        """SIGKILL, reap, and return the last phase it reported."""
        self.proc.kill()
        self._close()
        return self.seen[-1] if self.seen else "started"


def check_visible_versions(store: Store) -> list[int]:
    """Every visible version is complete and verifies."""
    versions = store.versions("maniac") if "maniac" in store.models() else []
    for version in versions:
        report = store.verify("maniac", version)
        assert report.ok, [report.describe(p) for p in report.problems]
    return versions


def test_concurrent_publishers_get_distinct_versions(backend: Backend, tmp_path: Path) -> None:
    store = backend.new()
    sizes = {"model.onnx": 40_000, "encoder.onnx": 10_000, "report/metrics.json": 0}
    sources = {f"p{i}": make_payload(tmp_path / f"run{i}", i, sizes) for i in range(8)}
    publishers = {ident: Publisher(store, src, ident, "lock") for ident, src in sources.items()}
    for p in publishers.values():
        p.wait_for("ready")
    for p in publishers.values():
        p.go()
    for p in publishers.values():  # all eight staged, all about to take the lock
        p.wait_for("lock")
    for p in publishers.values():
        p.go()
    got = {ident: p.finish() for ident, p in publishers.items()}

    assert sorted(got.values()) == list(range(1, 9))
    assert check_visible_versions(store) == list(range(1, 9))
    for ident, version in got.items():
        found = store.load("maniac", version)
        assert found.manifest.training == {"publisher": ident}
        for rel in sizes:
            assert found.manifest.files[rel].sha256 == sha256(sources[ident] / rel)
    assert backend.leftovers(store) == []


HOLD_POINTS = {
    "folder": [
        "copy:model.onnx",
        "sync:encoder.onnx",
        "sync-folders",
        "lock",
        "manifest:",
        "rename:",
    ],
    # S3: the number is claimed first, the files uploaded, then the manifest commits
    "s3": ["lock", "claimed:", "copy:model.onnx", "copy:report/plots", "manifest:", "rename:"],
}
RANDOM_KILLS = {"folder": 24, "s3": 12}  # each S3 trial starts boto3: fewer, for make test's time


def test_sigkill_never_leaves_a_partial_version(backend: Backend, tmp_path: Path) -> None:
    store = backend.new()
    sizes = {
        "model.safetensors": 2_000_000,
        "model.onnx": 1_500_000,
        "encoder.onnx": 500_000,
        "report/metrics.json": 0,
        "report/plots/confusion.png": 100_000,
    }
    source = make_payload(tmp_path / "run", 0, sizes)

    # calibrate: how long a publish takes here, from "go" to its last phase
    calibration = Publisher(store, source, "calibration")
    calibration.wait_for("ready")
    start = time.perf_counter()
    calibration.go()
    calibration.wait_for("published:")
    duration = time.perf_counter() - start
    published = [calibration.finish()]

    rng = random.Random(20261212)
    holds = HOLD_POINTS[backend.kind]
    trials: list[tuple[str, float]] = [(hold, 0.0) for hold in holds]
    trials += [("", rng.uniform(0.0, duration)) for _ in range(RANDOM_KILLS[backend.kind])]
    landed: list[str] = []
    for number, (hold, delay) in enumerate(trials):
        publisher = Publisher(store, source, f"trial{number}", hold)
        publisher.wait_for("ready")
        publisher.go()
        if hold:
            publisher.wait_for(hold)
        else:
            time.sleep(delay)
        last = publisher.kill()
        landed.append(last.split(":")[0] if hold else f"{last.split(':')[0]} (random)")
        versions = check_visible_versions(store)
        if last.startswith("published:") or last.startswith("done:"):
            published.append(int(last.split(":")[1]))
        assert set(published) <= set(versions)
        assert len(versions) == len(set(versions))

    leftovers = backend.leftovers(store)
    assert leftovers, "no kill landed inside a publish"
    report = store.gc(older_than=timedelta(0))
    assert sorted(report.removed) == leftovers
    assert report.kept_alive == [] and report.failed == []
    assert backend.leftovers(store) == []

    # the store still works: a killed lock holder released its lock with its death
    before = check_visible_versions(store)
    after = Publisher(store, source, "after")
    after.wait_for("ready")
    after.go()
    new = after.finish()
    assert new > max(before)
    assert check_visible_versions(store) == [*before, new]

    summary = {
        "trials": len(trials),
        "publish_seconds": round(duration, 3),
        "landed": dict(Counter(landed)),
        "visible_versions": check_visible_versions(store),
        "staging_left_and_collected": len(leftovers),
    }
    print("\nkill trials:", json.dumps(summary))
    assert landed[: len(holds)] == [hold.split(":")[0] for hold in holds]


def test_gc_spares_a_live_publisher_and_partial_work_is_invisible(
    backend: Backend, tmp_path: Path
) -> None:
    store = backend.new()
    source = make_payload(tmp_path / "run", 0, {"model.onnx": 10_000, "a/b.json": 0})
    publisher = Publisher(store, source, "slow", "rename:")
    publisher.wait_for("ready")
    publisher.go()
    publisher.wait_for("rename:")  # fully staged, manifest written, holding the lock

    assert store.models() == ["maniac"]
    assert store.versions("maniac") == []
    with pytest.raises(VersionNotFoundError, match="no versions"):
        store.resolve("maniac")
    report = store.gc(older_than=timedelta(0))
    assert report.removed == [] and len(report.kept_alive) == 1

    publisher.go()
    assert publisher.finish() == 1
    assert store.load("maniac").version == 1
    assert backend.leftovers(store) == []
