"""``gnet cv --jobs N`` and ``--scheduler tcp://…`` (issue 26): the serial run's results
whatever runs the units and in whichever order they finish; a failing unit named, the
others done. The Dask cluster is a real one, started here on 127.0.0.1 and stopped."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from gnet_cli import main
from training.cv import cross_validate
from training.cv_units import UnitsFailed
from training.data.folder import load_folder

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[1]
KITCHEN = REPO / "examples" / "kitchen"
DASK = Path(sys.executable).parent / "dask"
MODELS = "sec,wl,chain"


def _cv(out: Path, *extra: str) -> int:
    argv = ["cv", "--dataset", str(KITCHEN), "--models", MODELS, "--seeds", "2", "--trees", "5"]
    return main([*argv, "--out", str(out), "--no-progress", *extra])


MEASURED = ("loaded_mb", "step_ms")
"""What a unit's serving cost measures on the machine (memory, time): not a result to repeat."""


def _computed(serving: dict[str, Any] | None) -> dict[str, Any] | None:
    return None if serving is None else {k: v for k, v in serving.items() if k not in MEASURED}


def _units(out: Path) -> dict[str, Any]:
    """Every unit's record less its timing and measured memory, by path."""
    records = {}
    for path in sorted((out / "units").rglob("*.json")):
        record = json.loads(path.read_text())
        record.pop("seconds")
        record["serving"] = _computed(record["serving"])
        records[str(path.relative_to(out))] = record
    return records


def _figures(out: Path) -> dict[str, Any]:
    results = json.loads((out / "results.json").read_text())
    results.pop("seconds")
    results["serving"] = {m: _computed(cost) for m, cost in results["serving"].items()}
    return results


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("serial")
    assert _cv(out) == 0
    assert len(_units(out)) == 3 * 3 * 2  # models × kitchen's 3 declared folds × seeds
    return out


def test_two_local_processes_give_the_serial_results(serial: Path, tmp_path: Path) -> None:
    assert _cv(tmp_path, "--jobs", "2") == 0
    assert _units(tmp_path) == _units(serial)
    assert _figures(tmp_path) == _figures(serial)


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """``dask scheduler`` and two ``dask worker`` processes (one thread each) on 127.0.0.1."""
    if not DASK.is_file():
        pytest.fail(f"{DASK} is missing: dask[distributed] is in the train extra", pytrace=False)
    folder = tmp_path_factory.mktemp("dask")
    address_file = folder / "scheduler.json"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    logs = [open(folder / f"{name}.log", "w") for name in ("scheduler", "w0", "w1")]  # noqa: SIM115
    processes = [
        subprocess.Popen(
            [
                *(str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0"),
                *("--no-dashboard", "--scheduler-file", str(address_file)),
            ],
            stdout=logs[0],
            stderr=subprocess.STDOUT,
            env=env,
            cwd=REPO,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not address_file.is_file():
            if time.monotonic() > deadline or processes[0].poll() is not None:
                pytest.fail((folder / "scheduler.log").read_text(), pytrace=False)
            time.sleep(0.2)
        address = json.loads(address_file.read_text())["address"]
        for log in logs[1:]:
            processes.append(
                subprocess.Popen(
                    [
                        *(str(DASK), "worker", address, "--nworkers", "1", "--nthreads", "1"),
                        *("--host", "127.0.0.1", "--no-dashboard"),
                    ],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    env=env,
                    cwd=REPO,
                )
            )
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
        for log in logs:
            log.close()


def test_a_two_worker_dask_cluster_gives_the_serial_results(
    serial: Path, scheduler: str, tmp_path: Path
) -> None:
    assert _cv(tmp_path, "--scheduler", scheduler) == 0
    assert _units(tmp_path) == _units(serial)
    assert _figures(tmp_path) == _figures(serial)


@pytest.mark.parametrize("where", ["serial", "jobs", "dask"])
def test_a_failing_unit_is_named_and_the_others_complete(
    where: str, request: pytest.FixtureRequest, tmp_path: Path
) -> None:
    kitchen = load_folder(KITCHEN, announce=None)
    run: dict[str, Any] = {"jobs": 2} if where == "jobs" else {}
    if where == "dask":
        run["scheduler"] = request.getfixturevalue("scheduler")
    # An augmentation the chain family does not know: each chain unit raises at once.
    options = {"chain": {"augment": ("bogus",)}}
    with pytest.raises(UnitsFailed) as failed:
        cross_validate(
            ["sec", "chain"], 3, 1, tmp_path, KITCHEN, options, False, dataset=kitchen, **run
        )
    named = sorted(unit.name for unit, _ in failed.value.failures)
    assert named == [f"chain fold {k} seed 0" for k in range(3)]
    assert all("unknown augmentation 'bogus'" in why for _, why in failed.value.failures)
    assert sorted(p.name for p in (tmp_path / "units" / "sec").iterdir()) == [
        f"fold{k}-seed0.json" for k in range(3)
    ]
    assert not (tmp_path / "units" / "chain").exists()
    assert not (tmp_path / "results.json").exists()


def test_the_command_reports_each_failed_unit_on_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import training.families.chain as chain

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("planted")

    monkeypatch.setattr(chain, "fit", broken)
    argv = ["cv", "--dataset", str(KITCHEN), "--models", "sec,chain", "--seeds", "1"]
    assert main([*argv, "--out", str(tmp_path), "--no-progress"]) == 1
    lines = capsys.readouterr().err.splitlines()
    assert lines == [
        f"gnet cv: unit chain fold {k} seed 0 failed: RuntimeError: planted" for k in range(3)
    ]
    assert len(list((tmp_path / "units" / "sec").iterdir())) == 3
    shutil.rmtree(tmp_path / "units")


def test_an_unreachable_scheduler_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Port 9 (discard) on 127.0.0.1: nothing listens there.
    argv = ["cv", "--dataset", str(KITCHEN), "--models", "sec", "--seeds", "1"]
    argv += ["--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path), "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("gnet cv: --scheduler tcp://127.0.0.1:9: ") and err.count("\n") == 1


@pytest.mark.parametrize("address", ["127.0.0.1:8786", "tcp://127.0.0.1", "http://h:1"])
def test_a_malformed_scheduler_address_is_a_usage_error(
    address: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["cv", "--scheduler", address, "--out", str(tmp_path)])
    assert exit_.value.code == 2
    assert "expected tcp://HOST:PORT" in capsys.readouterr().err
