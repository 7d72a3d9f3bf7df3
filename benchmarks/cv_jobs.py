"""``gnet cv --jobs 1`` against ``--jobs 2``: the 15 chain units of MANIAC (5 folds × 3 seeds).

Both runs are the command itself (``gnet cv --dataset maniac --models chain --folds 5
--seeds 3``, ``OMP_NUM_THREADS=1``), each into a fresh folder, one after the other, timed
wall to wall (loading the data and the plots included). Their ``results.json`` figures must
agree to the last digit (timings apart), else nothing is saved. The issue's target: ``--jobs
2`` at least 1.7× faster on a 2-core machine.

The machine must be quiet: the load average, the CPU model and the cores are printed and
saved, and above a load of 1 nothing is measured unless ``--force`` (then the JSON says so).

    .venv/bin/python -m benchmarks.cv_jobs
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import REPO, data_root, machine, save, table

GNET = Path(sys.executable).parent / "gnet"


def run(jobs: int, out: Path) -> float:
    """Seconds of one ``gnet cv`` of the chain units with ``--jobs``."""
    argv = [str(GNET), "cv", "--dataset", "maniac", "--models", "chain", "--folds", "5"]
    argv += ["--seeds", "3", "--out", str(out), "--no-progress", "--jobs", str(jobs)]
    argv += ["--data-dir", str(data_root())]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    started = time.perf_counter()
    done = subprocess.run(argv, cwd=REPO, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - started
    if done.returncode != 0:
        sys.exit(f"gnet cv --jobs {jobs} failed:\n{done.stderr[-3000:]}")
    return seconds


def figures(out: Path) -> dict[str, Any]:
    results: dict[str, Any] = json.loads((out / "results.json").read_text())
    return results["models"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="measure even on a loaded machine")
    args = parser.parse_args()
    where = machine()
    load = where["load_average_1m"]
    print(f"load average at start: {load:.2f}; {where['cpu']}; {where['cores']} cores")
    if load > 1 and not args.force:
        sys.exit(f"the machine is busy (load {load:.2f} > 1): nothing measured (--force to)")
    with tempfile.TemporaryDirectory() as scratch:
        one = run(1, Path(scratch) / "jobs1")
        two = run(2, Path(scratch) / "jobs2")
        same = figures(Path(scratch) / "jobs1") == figures(Path(scratch) / "jobs2")
    if not same:
        sys.exit("--jobs 2 gave other figures than --jobs 1: nothing saved")
    speedup = one / two
    print(
        table(
            ["jobs", "wall seconds", "speed-up"],
            [["1", f"{one:.1f}", "1.00"], ["2", f"{two:.1f}", f"{speedup:.2f}"]],
        )
    )
    save(
        "cv_jobs",
        {
            "command": "gnet cv --dataset maniac --models chain --folds 5 --seeds 3 --jobs N",
            "units": 15,
            "seconds": {"jobs1": one, "jobs2": two},
            "speedup": speedup,
            "target_speedup": 1.7,
            "same_figures": same,
            "load_average_end_1m": os.getloadavg()[0],
            "forced_on_a_busy_machine": load > 1,
        },
    )


if __name__ == "__main__":
    main()
