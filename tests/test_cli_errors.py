"""Every ``gnet`` command answers bad input with one line on stderr and exit 2, no traceback:
a bad path, a missing dataset, a bad flag, an unknown choice."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from tests.service_fixtures import REPO, gnet

CASES = [
    (["train", "--data-dir", "{missing}"], "{missing}/maniac/training"),
    (["train", "--dataset", "msrc9", "--data-dir", "{missing}"], "{missing}"),
    (["reproduce", "--out", "{tmp}/out", "--seeds", "1", "--data-dir", "{missing}"], "{missing}"),
    (
        ["export-demo", "Chopping_14", "--data-dir", "{missing}", "--out", "{tmp}/a.json"],
        "{missing}",
    ),
    (["export-demo", "Chopping_14", "--out", "{missing}/a.json"], "{missing}/a.json"),
    (["train", "--epochs", "many"], "--epochs"),
    (["train", "--dataset", "imagenet"], "imagenet"),
    (["train", "--no-such-flag"], "--no-such-flag"),
    (["store", "list", "--no-such-flag"], "--no-such-flag"),
    (["serve", "--port", "99999"], "port"),
    (["no-such-command"], "no-such-command"),
]


@pytest.mark.parametrize(("args", "named"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, args: list[str], named: str) -> None:
    where = {"missing": str(tmp_path / "no" / "such"), "tmp": str(tmp_path)}
    argv = [a.format(**where) for a in args]
    done = subprocess.run(gnet(*argv), cwd=REPO, capture_output=True, text=True, timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[0].startswith("gnet") and "error" in lines[0]
    assert named.format(**where) in lines[0]
