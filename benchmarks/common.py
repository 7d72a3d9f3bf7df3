"""What every benchmark shares: the real inputs, the benchmark store, results files.

Inputs are the real MANIAC test windows (each as the request body a live
client would send: the window's keyframes) and the 221 MSRC-9 graphs, read
from ``GNET_DATA_DIR`` (default ``../shared/datasets``); a missing dataset
fails loudly. The store holds one MANIAC and one MSRC-9 model, trained with
the default recipes and published by the project's own ``gnet train
--publish`` command, so the benchmarks serve what a deployment would.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "benchmarks"
RESULTS = BENCH / "results"
WORK = BENCH / ".work"  # git-ignored: store, run folders, logs, profiles
STORE = WORK / "store"
MODELS = ("maniac", "msrc9")


def data_root() -> Path:
    from training.paths import data_dir

    root = data_dir()
    for folder in ("maniac", "msrc_9"):
        if not (root / folder).is_dir():
            sys.exit(f"dataset folder {root / folder} is missing: set GNET_DATA_DIR")
    return root


@dataclass(frozen=True)
class Inputs:
    """Request bodies (JSON-ready dicts) and the graphs training builds from them."""

    maniac_bodies: list[dict[str, Any]]  # one per MANIAC test window
    msrc9_bodies: list[dict[str, Any]]  # one per MSRC-9 graph
    maniac_windows: list[Any]  # training.data.windows.Window, same order as the bodies


def load_inputs() -> Inputs:
    """The MANIAC test windows under the default recipe's spec, and every MSRC-9 graph."""
    from training.data.msrc9 import load_msrc9
    from training.experiment import prepare_maniac
    from training.recipe import recipe_for

    root = data_root()
    prepared = prepare_maniac(root, recipe_for("maniac"))
    sequences = prepared.sequences["test"]
    bodies = []
    for window in prepared.windows["test"]:
        keyframes = sequences[window.sequence_index].sequence.keyframes[window.start : window.stop]
        bodies.append({"keyframes": [k.model_dump(mode="json") for k in keyframes]})
    msrc9 = [g.sequence.model_dump(mode="json") for g in load_msrc9(root)]
    return Inputs(bodies, msrc9, list(prepared.windows["test"]))


def gnet(*args: str) -> list[str]:
    return [sys.executable, "-m", "gnet_cli", *args]


def build_store(store: Path = STORE) -> Path:
    """Train and publish MANIAC and MSRC-9 (default recipes) unless the store has them."""
    root = data_root()
    for dataset in MODELS:
        versions = store / dataset / "versions"
        if versions.is_dir() and any(versions.iterdir()):
            continue
        out = WORK / f"run-{dataset}"
        print(f"training and publishing {dataset} into {store} …", flush=True)
        done = subprocess.run(
            gnet(
                "train",
                "--dataset",
                dataset,
                "--no-progress",
                "--data-dir",
                str(root),
                "--out",
                str(out),
                "--publish",
                dataset,
                "--alias",
                "production",
                "--store",
                str(store),
            ),
            cwd=REPO,
            capture_output=True,
            text=True,
        )
        (WORK / f"train-{dataset}.log").write_text(done.stdout + done.stderr)
        if done.returncode != 0:
            sys.exit(f"gnet train --dataset {dataset} failed:\n{done.stderr[-3000:]}")
    return store


def machine() -> dict[str, Any]:
    """The machine and what else was running on it, saved with every result."""
    cpu = next(
        (
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        ),
        platform.processor(),
    )
    busy = subprocess.run(
        ["pgrep", "-af", "docker build|docker-compose|dockerd|buildkit"],
        capture_output=True,
        text=True,
    ).stdout.strip()
    memory = Path("/proc/meminfo").read_text().split("\n")[0].split()[1]
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_gib": round(int(memory) / 2**20, 1),
        "python": platform.python_version(),
        "load_average_1m": os.getloadavg()[0],
        "other_load": busy.splitlines(),
        "git_commit": subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
        ).stdout.strip(),
        "working_tree_changed": bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                cwd=REPO,
                capture_output=True,
                text=True,
            ).stdout.strip()
        ),
        **served_code(),
    }


def served_code() -> dict[str, Any]:
    """The commit of the code the servers ran, when it was not this tree's."""
    tree = os.environ.get("GNET_BENCH_SERVE_TREE")
    if not tree:
        return {}
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=tree, capture_output=True, text=True
    ).stdout.strip()
    return {"served_tree": tree, "served_commit": commit}


QUIET_LOAD = 1.0  # the 1-minute load average above which a benchmark records nothing
# The load when the benchmark started (this module is imported first thing): what a
# script that calls save() without guard()'s record is held to (GNET_BENCH_FORCE=1
# saves anyway, marked).
LOAD_AT_IMPORT = os.getloadavg()[0]


def guard(force: bool) -> dict[str, Any]:
    """The machine at a benchmark's start, printed: its CPU, cores and load average.

    Figures taken on a busy machine measure the other work, so :func:`save` records
    nothing when this load was above :data:`QUIET_LOAD`, unless ``force`` (which marks
    the JSON ``"forced": true``)."""
    found = machine()
    found["forced"] = force
    print(
        f"machine: {found['cpu']}, {found['cores']} cores; "
        f"1-minute load average at the start {found['load_average_1m']:.2f}",
        flush=True,
    )
    if found["load_average_1m"] > QUIET_LOAD and not force:
        print(f"the load is above {QUIET_LOAD}: the figures will be printed, not saved")
    return found


def save(name: str, figures: dict[str, Any], at_start: dict[str, Any] | None = None) -> Path | None:
    """``benchmarks/results/<name>.json``: the figures, when and where they were measured.

    ``at_start`` is :func:`guard`'s record: with it, nothing is saved when the load was
    above :data:`QUIET_LOAD` at the start and the run was not forced; without it, the
    load when this module was imported (the script's start) is."""
    if at_start is None:
        at_start = {
            "load_average_1m": LOAD_AT_IMPORT,
            "forced": os.environ.get("GNET_BENCH_FORCE") == "1",
        }
    if at_start:
        busy = at_start["load_average_1m"] > QUIET_LOAD
        print(
            f"load average at the start {at_start['load_average_1m']:.2f}, "
            f"now {os.getloadavg()[0]:.2f}"
        )
        if busy and not at_start["forced"]:
            print(f"not saved: the load was above {QUIET_LOAD} at the start (--force to save)")
            return None
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    record = {
        "benchmark": name,
        "measured_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": machine(),
        "load_average_at_start": at_start["load_average_1m"],
        "machine_at_start": at_start,
        **figures,
    }
    path.write_text(json.dumps(record, indent=2) + "\n")
    print(f"saved {path.relative_to(REPO)}")
    return path


def table(header: list[str], rows: Iterable[list[Any]]) -> str:
    """A GitHub-style markdown table (also what the README shows)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def cycling(run: Callable[[Any], object], items: list[Any]) -> Callable[[], object]:
    """A no-argument call running ``run`` on the next item each time, round the list
    (so a benchmark never times the same cached input twice in a row)."""
    position = [0]

    def call() -> object:
        position[0] = (position[0] + 1) % len(items)
        return run(items[position[0]])

    return call


def median_seconds(run: Callable[[], object], repeats: int, warmup: int = 20) -> float:
    """Median wall time of ``run()`` over ``repeats`` calls, after ``warmup`` calls."""
    for _ in range(warmup):
        run()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        run()
        times.append(time.perf_counter() - started)
    return statistics.median(times)
