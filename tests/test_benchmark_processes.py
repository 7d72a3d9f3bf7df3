"""The processes a benchmark starts are stopped when it ends, however it ends
(``benchmarks/processes.py``): a server left listening after its benchmark skews the next
one's figures and holds its port."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from benchmarks import processes
from benchmarks.server import Server
from tests.service_fixtures import REPO

# A benchmark that starts a server which starts a worker of its own (as MLServer does),
# writes their pids, then ends as told: returns, raises, or waits to be signalled.
BENCHMARK = """
import subprocess, sys, time
from pathlib import Path
from benchmarks import processes
out, ending = Path(sys.argv[1]), sys.argv[2]
server = processes.start([sys.executable, "-c", '''
import subprocess, sys, time
worker = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)"])
print(worker.pid, flush=True)
time.sleep(300)
'''], stdout=subprocess.PIPE, text=True)
worker = server.stdout.readline().strip()
out.write_text(f"{server.pid} {worker}")
if ending == "raise":
    raise RuntimeError("the benchmark failed")
if ending == "return":
    sys.exit(0)
time.sleep(300)
"""


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return True
    return state in ("Z", "X")  # a zombie runs nothing; its parent reaps it


def _wait_gone(pids: list[int], within_s: float = 30) -> list[int]:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        left = [pid for pid in pids if not _gone(pid)]
        if not left:
            return []
        time.sleep(0.1)
    return left


def _interruptible() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("ending", ["return", "raise", "sigterm", "sigint", "sigkill"])
def test_a_benchmarks_processes_end_with_it(tmp_path: Path, ending: str) -> None:
    out = tmp_path / "pids"
    benchmark = subprocess.Popen(
        [sys.executable, "-c", BENCHMARK, str(out), ending],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        # A shell without job control starts a background job with SIGINT ignored, and
        # children inherit that: the benchmark must meet SIGINT as a terminal would send it.
        preexec_fn=_interruptible,
    )
    try:
        deadline = time.monotonic() + 30
        while not (out.exists() and len(out.read_text().split()) == 2):
            assert benchmark.poll() is None, "the benchmark ended before it started its server"
            assert time.monotonic() < deadline, "the server never started"
            time.sleep(0.05)
        server, worker = (int(pid) for pid in out.read_text().split())
        signals = {"sigterm": signal.SIGTERM, "sigint": signal.SIGINT, "sigkill": signal.SIGKILL}
        if ending in signals:
            benchmark.send_signal(signals[ending])
        benchmark.wait(timeout=60)
        # Killed outright, the benchmark runs nothing more: the kernel signals the server
        # (its parent died), and the server's own workers are its to stop.
        watched = [server] if ending == "sigkill" else [server, worker]
        assert _wait_gone(watched) == [], f"still running after the benchmark ended ({ending})"
    finally:
        if benchmark.poll() is None:
            benchmark.kill()
        if out.exists():
            for pid in map(int, out.read_text().split()):
                if not _gone(pid):
                    os.kill(pid, signal.SIGKILL)


def test_a_server_that_never_gets_ready_is_stopped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``gnet serve`` of an empty store listens but is never ready: the benchmark's Server
    fails within its bound, and the process it started is gone."""
    started: list[int] = []
    original = processes.start

    def recorded(command: list[str], **popen: Any) -> subprocess.Popen[Any]:
        process = original(command, **popen)
        started.append(process.pid)
        return process

    monkeypatch.setattr(processes, "start", recorded)
    (tmp_path / "store").mkdir()
    with pytest.raises(RuntimeError, match="gnet serve"):
        Server(tmp_path / "store", log_name="server-never-ready", ready_timeout_s=3)
    assert len(started) == 1
    assert _wait_gone(started) == []
    assert processes.live_pids() == []
