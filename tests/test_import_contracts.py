"""The import contracts of pyproject.toml (issue 26), held by import-linter: they hold here,
and they break on a planted cycle or a planted upward import (a copy of the packages)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).parent / "lint-imports"
PACKAGES = ("scene_graph", "model_store", "training", "service", "gnet_cli", "gnet_client")


def _lint(root: Path) -> subprocess.CompletedProcess[str]:
    if not LINT.is_file():
        pytest.fail(f"{LINT} is missing: import-linter is in the dev extra", pytrace=False)
    # The copy first on the path: the editable install's finder comes after sys.path.
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run(
        [str(LINT), "--no-cache"], cwd=root, env=env, capture_output=True, text=True
    )


def test_the_contracts_hold() -> None:
    done = _lint(REPO)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "0 broken" in done.stdout


@pytest.mark.parametrize(
    ("module", "planted", "broken"),
    [
        # the cycle issue 26 removed, back as the lazy import it was
        (
            "training/data/dataset.py",
            "def _planted() -> None:\n    from training.data.folder import load_folder\n",
            "no import cycle inside a package BROKEN",
        ),
        (
            "training/cv_report.py",
            "def _planted() -> None:\n    from training.cv import summarise\n",
            "no import cycle inside a package BROKEN",
        ),
        (
            "service/dataplane/parsing.py",
            "def _planted() -> None:\n    from service.v2 import ServerMetadata\n",
            "no import cycle inside a package BROKEN",
        ),
        (
            "scene_graph/spec.py",
            "def _planted() -> None:\n    from training.recipe import Recipe\n",
            "above them BROKEN",
        ),
        (
            "service/runtime.py",
            "def _planted() -> None:\n    import torch\n",
            "the service never imports torch nor the training stack BROKEN",
        ),
    ],
)
def test_a_planted_import_breaks_a_contract(
    tmp_path: Path, module: str, planted: str, broken: str
) -> None:
    for package in PACKAGES:
        shutil.copytree(REPO / package, tmp_path / package, ignore=shutil.ignore_patterns("*.pyc"))
    shutil.copy(REPO / "pyproject.toml", tmp_path)
    assert _lint(tmp_path).returncode == 0  # the copy holds, as the repository does
    with (tmp_path / module).open("a") as file:
        file.write("\n\n" + planted)
    done = _lint(tmp_path)
    assert done.returncode != 0
    assert broken in " ".join(done.stdout.split()), done.stdout


PAGE = REPO / "service" / "demo_page"


def _page_imports(folder: Path) -> dict[str, set[str]]:
    """Each page module's ``import … from "./x.js"`` targets."""
    found = re.compile(r'^\s*import\b[^;]*?from\s+"\./([\w.]+\.js)"', re.MULTILINE | re.DOTALL)
    return {p.name: set(found.findall(p.read_text())) for p in sorted(folder.glob("*.js"))}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph``, or None."""
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for child in sorted(graph.get(node, ())):
            if state.get(child) == 1:
                return [*path[path.index(child) :], child]
            if child not in state and (cycle := visit(child)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_pages_modules_import_one_another_without_a_cycle() -> None:
    graph = _page_imports(PAGE)
    assert {"demo.js", "controls.js", "sources.js"} <= set(graph)
    assert graph["controls.js"] and graph["sources.js"]  # the parser reads their imports
    assert _cycle(graph) is None, _cycle(graph)


def test_a_planted_page_cycle_is_found(tmp_path: Path) -> None:
    for js in PAGE.glob("*.js"):
        shutil.copy(js, tmp_path)
    with (tmp_path / "page.js").open("a") as planted:
        planted.write('\nimport { wire } from "./controls.js";\n')
    cycle = _cycle(_page_imports(tmp_path))
    assert cycle is not None and set(cycle) == {"controls.js", "page.js"}


def test_the_cycle_issue_26_removed_would_be_found(tmp_path: Path) -> None:
    for js in PAGE.glob("*.js"):
        shutil.copy(js, tmp_path)
    with (tmp_path / "sources.js").open("a") as planted:
        planted.write('\nimport { restartStream, relayout, pause } from "./demo.js";\n')
    cycle = _cycle(_page_imports(tmp_path))
    assert cycle is not None and {"demo.js", "sources.js"} <= set(cycle)
