"""``gnet store …`` through ``gnet_cli.main``: JSON output, exit codes, error lines."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest

from gnet_cli import main
from model_store import ModelStore, Store, open_store
from model_store._staging import STAGING
from tests.store_backends import Backend, version_key
from tests.test_model_store import backend, flip, make_payload, publish

__all__ = ["backend"]  # the fixture, parametrized over the folder and S3 backends


@pytest.fixture
def root(backend: Backend, tmp_path: Path) -> Store:
    store = backend.new()
    for seed in range(3):
        publish(store, make_payload(tmp_path / f"run{seed}", seed, {"m.onnx": 1000, "r/x.json": 0}))
    return store


class Cli:
    def __init__(self, capsys: pytest.CaptureFixture[str], store: Store | str) -> None:
        self.capsys = capsys
        self.url = store if isinstance(store, str) else store.url
        self.store = open_store(self.url)

    def __call__(self, *args: str, as_json: bool = True) -> tuple[int, Any, str]:
        argv = ["store", *args, "--store", self.url, *(["--json"] if as_json else [])]
        code = main(argv)
        out, err = self.capsys.readouterr()
        return code, (json.loads(out) if as_json and out else out), err


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str], root: Store) -> Cli:
    return Cli(capsys, root)


def test_list(cli: Cli) -> None:
    code, out, err = cli("list")
    assert (code, err) == (0, "")
    assert out == {
        "store": cli.url,
        "models": [{"name": "maniac", "versions": [1, 2, 3], "aliases": {}}],
    }
    cli("promote", "maniac", "2")
    code, out, _ = cli("list", "maniac")
    assert code == 0
    assert [(r["version"], r["aliases"]) for r in out["versions"]] == [
        (1, []),
        (2, ["production"]),
        (3, []),
    ]
    store = cli.store
    for row in out["versions"]:
        manifest = store.manifest("maniac", row["version"])
        assert row["size"] == manifest.total_size > 1000
        assert row["created_at"] == manifest.created_at.isoformat()
    code, text, _ = cli("list", as_json=False)
    assert code == 0 and "maniac" in text


def test_list_of_a_missing_store_creates_nothing(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, out, _ = Cli(capsys, str(tmp_path / "nowhere"))("list")
    assert (code, out["models"]) == (0, [])
    assert not (tmp_path / "nowhere").exists()


def test_show(cli: Cli) -> None:
    code, out, _ = cli("show", "maniac:2")
    assert code == 0
    assert (out["name"], out["version"], out["aliases"]) == ("maniac", 2, [])
    assert out["path"] == f"{cli.url}/maniac/versions/2"
    assert sorted(out["files"]) == ["m.onnx", "r/x.json"]
    assert out["classes"]["recognition"] == ["chopping", "cutting"]
    assert cli("show", "maniac")[1]["version"] == 3  # latest
    cli("promote", "maniac", "1")
    assert cli("show", "maniac")[1]["version"] == 1  # production
    code, out, _ = cli("show", "maniac:production", "--verify")
    assert (code, out["version"], out["verified"], out["aliases"]) == (0, 1, True, ["production"])
    code, text, _ = cli("show", "maniac:1", as_json=False)
    assert code == 0 and "m.onnx" in text


LOOKUPS = [
    ("show", "nosuch"),
    ("show", "maniac:abc"),  # an alias that was never set (issue 20: it exited 1)
    ("show", "maniac:9"),
    ("verify", "maniac:9"),
    ("list", "nosuch"),
    ("promote", "maniac", "9"),
    ("rollback", "maniac", "--alias", "staging"),
    ("history", "nosuch"),
    ("delete", "maniac", "9"),
]


@pytest.mark.parametrize("args", LOOKUPS, ids=[" ".join(a) for a in LOOKUPS])
def test_a_lookup_of_something_not_there_exits_2(cli: Cli, args: tuple[str, ...]) -> None:
    code, _, err = cli(*args)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and err.startswith(f"gnet store {args[0]}: error:")


def test_promote_and_rollback(cli: Cli) -> None:
    code, out, _ = cli("promote", "maniac", "1", "--alias", "production", "--who", "ci")
    assert code == 0
    assert {k: out[k] for k in ("alias", "from", "to", "who")} == {
        "alias": "production",
        "from": None,
        "to": 1,
        "who": "ci",
    }
    cli("promote", "maniac", "3")
    code, out, _ = cli("rollback", "maniac", "--alias", "production")
    assert (code, out["from"], out["to"]) == (0, 3, 1)
    assert cli.store.aliases("maniac") == {"production": 1}


def test_promote_and_rollback_refuse_a_corrupt_version(backend: Backend, cli: Cli) -> None:
    """The defect: promote moved production to a corrupt version with exit 0."""
    cli("promote", "maniac", "1")
    flip(backend, cli.store, version_key("maniac", 2, "m.onnx"))
    code, out, err = cli("promote", "maniac", "2")
    assert (code, out) == (2, "")
    assert err.count("\n") == 1 and "corrupt" in err and "maniac:2: m.onnx" in err
    cli("promote", "maniac", "3")
    flip(backend, cli.store, version_key("maniac", 1, "r/x.json"))
    code, _, err = cli("rollback", "maniac")
    assert code == 2 and "maniac:1: r/x.json" in err
    assert cli.store.aliases("maniac") == {"production": 3}


@pytest.mark.parametrize(
    ("args", "message", "exit_code"),
    [
        # A lookup of something not there is bad input: exit 2, as the README's rule says.
        (["promote", "maniac", "9"], "model maniac has no version 9; versions: [1, 2, 3]", 2),
        (["promote", "maniac", "1", "--alias", "latest"], "'latest' is computed", 1),
        (["promote", "bert", "1"], "no model 'bert'", 2),
        (["rollback", "maniac"], "alias 'production' was never set", 2),
        (["show", "maniac:canary"], "no alias 'canary'", 2),
        (["show", "maniac:7"], "no version 7", 2),
        (["delete", "maniac", "8"], "no version 8", 2),
        (["history", "maniac", "--alias", "latest", "--at", "2026-01-01T00:00:00Z"], "latest", 1),
    ],
)
def test_errors_are_one_line_and_exit_1_or_2(
    cli: Cli, args: list[str], message: str, exit_code: int
) -> None:
    code, out, err = cli(*args)
    assert (code, out) == (exit_code, "")
    assert err.count("\n") == 1 and message in err and err.startswith("gnet store ")


@pytest.mark.parametrize(
    "args",
    [
        ["show", "../x"],
        ["show", "maniac:"],
        ["list", ".hidden"],
        ["promote", "maniac", "0"],
        ["promote", "maniac", "two"],
        ["promote", "maniac", "1", "--alias", "a/b"],
        ["history", "maniac", "--at", "yesterday"],
        ["delete", "a/b", "1"],
        ["frobnicate"],
    ],
)
def test_usage_errors_exit_2(backend: Backend, cli: Cli, args: list[str]) -> None:
    before = backend.keys(cli.store)
    with pytest.raises(SystemExit) as caught:
        cli(*args)
    assert caught.value.code == 2
    assert "error" in cli.capsys.readouterr().err
    assert backend.keys(cli.store) == before


def test_history(cli: Cli) -> None:
    t0 = datetime.now(UTC).isoformat()
    cli("promote", "maniac", "1")
    t1 = datetime.now(UTC).isoformat()
    cli("promote", "maniac", "2")
    cli("promote", "maniac", "3", "--alias", "staging")
    code, out, _ = cli("history", "maniac")
    assert code == 0
    assert [(e["alias"], e["from"], e["to"]) for e in out["entries"]] == [
        ("production", None, 1),
        ("production", 1, 2),
        ("staging", None, 3),
    ]
    assert all(set(e) == {"time", "alias", "from", "to", "who"} for e in out["entries"])
    code, out, _ = cli("history", "maniac", "--alias", "staging")
    assert [e["to"] for e in out["entries"]] == [3]
    assert cli("history", "maniac", "--alias", "production", "--at", t0)[1]["aliases"] == {
        "production": None
    }
    assert cli("history", "maniac", "--at", t1)[1]["aliases"] == {
        "production": 1,
        "staging": None,
    }
    naive = datetime.now(UTC).replace(tzinfo=None).isoformat()  # read as UTC
    assert cli("history", "maniac", "--at", naive)[1]["aliases"] == {"production": 2, "staging": 3}


def test_verify(backend: Backend, cli: Cli) -> None:
    code, out, err = cli("verify")
    assert (code, out["ok"], err) == (0, True, "")
    assert [(r["name"], r["version"], r["checked"]) for r in out["reports"]] == [
        ("maniac", v, 2) for v in (1, 2, 3)
    ]
    flip(backend, cli.store, version_key("maniac", 2, "r/x.json"))
    code, out, err = cli("verify", "maniac")
    assert (code, out["ok"]) == (1, False)
    assert [r["ok"] for r in out["reports"]] == [True, False, True]
    assert out["reports"][1]["problems"][0]["file"] == "r/x.json"
    assert "maniac:2/r/x.json" in err
    assert cli("verify", "maniac:1")[0] == 0
    assert cli("verify", "maniac:2")[0] == 1
    cli("promote", "maniac", "2")  # refused: maniac:2 is corrupt, production stays unset
    assert cli("verify", "maniac:production")[0] == 2  # so this looks up an alias not there
    code, text, err = cli("verify", as_json=False)
    assert code == 1 and "maniac:2: r/x.json:" in text and "r/x.json" in err
    code, _, err = cli("show", "maniac:2", "--verify")
    assert code == 1 and "r/x.json" in err


def test_delete(cli: Cli) -> None:
    cli("promote", "maniac", "2")
    code, _, err = cli("delete", "maniac", "2")
    assert code == 1 and "maniac:2 is pointed at by alias production" in err
    code, out, _ = cli("delete", "maniac", "2", "--force")
    assert code == 0
    assert out == {
        "name": "maniac",
        "version": 2,
        "deleted": True,
        "aliases_removed": ["production"],
    }
    assert cli("list", "maniac")[1]["versions"][1]["version"] == 3
    assert cli("delete", "maniac", "3")[0] == 0
    assert [r["version"] for r in cli("list", "maniac")[1]["versions"]] == [1]


def test_gc(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    store = ModelStore(tmp_path / "store")
    publish(store, make_payload(tmp_path / "run", 0, {"m.onnx": 10}))
    cli = Cli(capsys, store)
    dead = store.root / STAGING / "publish.otherhost.12345.1.abc"
    dead.mkdir(parents=True)
    (dead / "model.onnx").write_bytes(b"partial")
    code, out, _ = cli("gc")
    assert (code, out["removed"], out["kept_recent"]) == (0, [], [dead.name])
    code, out, _ = cli("gc", "--older-than-minutes", "0")
    assert (code, out["removed"], out["older_than_minutes"]) == (0, [dead.name], 0.0)
    assert not dead.exists()


def test_store_defaults_to_gnet_store(
    root: Store, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("GNET_STORE", root.url)
    assert main(["store", "list", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["models"][0]["versions"] == [1, 2, 3]
