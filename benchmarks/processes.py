"""The processes a benchmark starts (servers, peers, load clients), stopped when it ends.

However the benchmark ends: returned, raised, interrupted (Ctrl-C), terminated
(``SIGTERM``, which is made a :class:`SystemExit` so that every ``finally`` and
context manager runs), or killed outright (``SIGKILL``: the kernel then sends
each process started here ``SIGTERM``, ``PR_SET_PDEATHSIG``). Each process leads a
session of its own, so stopping it stops what it started too (MLServer's
workers, a ``taskset``-wrapped command's children): ``SIGTERM`` to the group,
then ``SIGKILL`` to whatever is left of it after a grace period.

Start them from the main thread: the kernel's parent-death signal follows the
thread that started a process, not the whole benchmark.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Any

PR_SET_PDEATHSIG = 1
GRACE_S = 15.0

_live: dict[int, subprocess.Popen[Any]] = {}
_lock = threading.Lock()
_installed = False


def _die_with_parent() -> None:  # runs in the child, between fork and exec
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _terminated(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def _install() -> None:
    global _installed
    if _installed:
        return
    _installed = True
    atexit.register(stop_all)
    main = threading.current_thread() is threading.main_thread()
    if main and signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
        signal.signal(signal.SIGTERM, _terminated)


def start(command: list[str], **popen: Any) -> subprocess.Popen[Any]:
    """``subprocess.Popen(command, **popen)`` in a session of its own, registered to be
    stopped (:func:`stop`) when this process ends if nothing stopped it before."""
    _install()
    process: subprocess.Popen[Any] = subprocess.Popen(
        command, start_new_session=True, preexec_fn=_die_with_parent, **popen
    )
    with _lock:
        _live[process.pid] = process
    return process


def stop(process: subprocess.Popen[Any], grace_s: float = GRACE_S) -> None:
    """``SIGTERM`` to the process's group, ``SIGKILL`` to the group after ``grace_s``; every
    process of the group is gone when this returns (or unkillable)."""
    with _lock:
        _live.pop(process.pid, None)
    _signal_group(process.pid, signal.SIGTERM)
    try:
        process.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        _signal_group(process.pid, signal.SIGKILL)
        process.wait(timeout=grace_s)
    # The leader has gone; whatever it started and left behind goes with its group.
    deadline = time.monotonic() + grace_s
    while _group_alive(process.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    _signal_group(process.pid, signal.SIGKILL)


def stop_all() -> None:
    """Stop every process started here and not stopped yet."""
    with _lock:
        left = list(_live.values())
    for process in left:
        try:
            stop(process)
        except Exception as error:  # stop the others still
            print(f"could not stop process {process.pid}: {error}", file=sys.stderr)


def live_pids() -> list[int]:
    """The processes started here and not stopped yet."""
    with _lock:
        return list(_live)


def _signal_group(pgid: int, signum: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signum)


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
