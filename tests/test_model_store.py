"""The model store in one process: publish/resolve, integrity, aliases, names, delete, gc.

The multi-process guarantees (concurrent publishers, SIGKILL at random
points) are in ``test_model_store_processes.py``, the CLI in
``test_model_store_cli.py``; both reuse the helpers defined here.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from model_store import (
    LATEST,
    MANIFEST,
    MANIFEST_DIGEST,
    AliasError,
    AliasNotFoundError,
    ChecksumMismatchError,
    CorruptManifestError,
    FileNotListedError,
    IntegrityError,
    InvalidNameError,
    Manifest,
    MissingFileError,
    ModelNotFoundError,
    ModelStore,
    NotFoundError,
    PublishError,
    StoreError,
    Tag,
    UnexpectedFileError,
    VersionInUseError,
    VersionNotFoundError,
    default_store_root,
)
from model_store._staging import STAGING, host_tag, process_start

REPO = Path(__file__).resolve().parents[1]

# Every kind of file a training run publishes, one of them two folders deep.
PAYLOAD = {
    "model.safetensors": 48_000,
    "model.onnx": 32_000,
    "encoder.onnx": 16_000,
    "report/metrics.json": 0,
    "report/plots/confusion.png": 5_000,
}
FILES = sorted(PAYLOAD)
FIELDS: dict[str, Any] = {
    "training": {"dataset": "maniac", "epochs": 3, "lr": 0.001},
    "data_fingerprint": "sha256:" + "ab" * 32,
    "input_spec": {"window": 4, "objects": ["Hand", "Knife"], "temporal_edges": True},
    "classes": {"recognition": ["chopping", "cutting"], "prediction": ["chopping", "cutting"]},
    "metrics": {"test": {"recognition": {"accuracy": 0.81}}},
    "onnx": {"model": {"file": "model.onnx", "inputs": ["x"], "outputs": ["y"], "opset": 17}},
    "git_commit": "0123abc",
}


def make_payload(folder: Path, seed: int = 0, sizes: dict[str, int] | None = None) -> Path:
    """Write a training-like output folder of deterministic pseudo-random bytes."""
    for rel, size in (sizes or PAYLOAD).items():
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if rel.endswith(".json"):
            path.write_text(json.dumps({"seed": seed, "accuracy": 0.81}))
        else:
            block = hashlib.sha256(f"{seed}:{rel}".encode()).digest()
            path.write_bytes((block * (size // len(block) + 1))[:size])
    return folder


def publish(store: ModelStore, source: Path, name: str = "maniac", **overrides: Any) -> Manifest:
    return store.publish(name, source, **{**FIELDS, **overrides})


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def store(tmp_path: Path) -> ModelStore:
    return ModelStore(tmp_path / "store")


@pytest.fixture
def source(tmp_path: Path) -> Path:
    return make_payload(tmp_path / "run")


def flip_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    if not data:
        data.extend(b"x")  # an empty file "flipped" gains a byte
    else:
        data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


# -- publish and resolve -----------------------------------------------------------------


def test_publish_and_resolve_round_trip(store: ModelStore, source: Path) -> None:
    before = datetime.now(UTC)
    manifest = publish(store, source)
    assert (manifest.name, manifest.version) == ("maniac", 1)
    assert before <= manifest.created_at <= datetime.now(UTC)
    assert manifest.created_at.utcoffset() == timedelta(0)
    for field, value in FIELDS.items():
        assert getattr(manifest, field) == value
    assert sorted(manifest.files) == FILES
    for rel in FILES:
        assert manifest.files[rel].size == (source / rel).stat().st_size
        assert manifest.files[rel].sha256 == sha256(source / rel)

    found = store.resolve("maniac")
    assert found.manifest == manifest
    assert found.path == store.root / "maniac" / "versions" / "1"
    assert found.alias == LATEST
    for rel in FILES:
        assert found.file(rel).read_bytes() == (source / rel).read_bytes()
    on_disk = json.loads((found.path / MANIFEST).read_text())
    assert Manifest.model_validate(on_disk) == manifest
    assert on_disk["created_at"].endswith("Z")
    assert (found.path / MANIFEST_DIGEST).read_text().split()[0] == sha256(found.path / MANIFEST)
    assert store.verify("maniac", 1).ok
    assert store.models() == ["maniac"]
    assert store.versions("maniac") == [1]
    assert not list((store.root / STAGING).iterdir())


def test_publish_from_a_mapping(store: ModelStore, source: Path) -> None:
    manifest = store.publish(
        "maniac",
        {
            "weights/model.safetensors": source / "model.safetensors",
            "m.onnx": source / "model.onnx",
        },
        **FIELDS,
    )
    assert sorted(manifest.files) == ["m.onnx", "weights/model.safetensors"]
    found = store.load("maniac", 1)
    assert found.file("m.onnx").read_bytes() == (source / "model.onnx").read_bytes()


def test_resolved_file_refuses_unlisted_paths(store: ModelStore, source: Path) -> None:
    found = store.resolve(publish(store, source).name, 1)
    with pytest.raises(FileNotListedError, match=re.escape("nope.onnx")):
        found.file("nope.onnx")
    for bad in ("../aliases.json", "/etc/passwd", "report/../model.onnx"):
        with pytest.raises(InvalidNameError):
            found.file(bad)
    with pytest.raises(FileNotListedError):
        found.file(MANIFEST)


def test_versions_increase_and_resolve_by_number(store: ModelStore, tmp_path: Path) -> None:
    for seed in range(3):
        publish(store, make_payload(tmp_path / f"run{seed}", seed))
    assert store.versions("maniac") == [1, 2, 3]
    assert store.resolve("maniac").version == 3
    second = store.resolve("maniac", 2)
    assert second.file("model.onnx").read_bytes() == (tmp_path / "run1/model.onnx").read_bytes()


@pytest.mark.parametrize(
    ("files", "error", "message"),
    [
        ({}, PublishError, "nothing to publish"),
        ({MANIFEST: "model.onnx"}, PublishError, "store's own"),
        ({MANIFEST_DIGEST: "model.onnx"}, PublishError, "store's own"),
        ({"missing.bin": "missing.bin"}, PublishError, "missing.bin"),
        ({"a": "model.onnx", "a/b": "model.onnx"}, PublishError, "both a file and a folder"),
        ({"report": "report"}, PublishError, "not a file"),
        ({"../x": "model.onnx"}, InvalidNameError, r"\.\./x"),
        ({"/abs": "model.onnx"}, InvalidNameError, "/abs"),
        ({"a//b": "model.onnx"}, InvalidNameError, "a//b"),
        ({"a\\b": "model.onnx"}, InvalidNameError, "a"),
    ],
)
def test_publish_refuses_bad_files_before_writing(
    store: ModelStore, source: Path, files: dict[str, str], error: type, message: str
) -> None:
    with pytest.raises(error, match=message):
        store.publish("maniac", {k: source / v for k, v in files.items()}, **FIELDS)
    assert not store.root.exists()


def test_publish_refuses_bad_manifest_fields(store: ModelStore, source: Path) -> None:
    with pytest.raises(PublishError, match="classes"):
        publish(store, source, classes={"recognition": "not a list"})
    with pytest.raises(PublishError, match="data_fingerprint"):
        publish(store, source, data_fingerprint=None)
    assert not store.root.exists()


def test_manifest_forbids_unknown_fields(store: ModelStore, source: Path) -> None:
    body = publish(store, source).model_dump(mode="json")
    with pytest.raises(ValueError, match="surprise"):
        Manifest.model_validate({**body, "surprise": 1})
    with pytest.raises(ValueError, match="sha256"):
        Manifest.model_validate({**body, "files": {"x": {"size": 1, "sha256": "short"}}})
    with pytest.raises(ValueError, match="timezone"):
        Manifest.model_validate({**body, "created_at": "2026-01-01T00:00:00"})
    assert Manifest.model_validate({**body, "training": {"anything": [1, {"goes": None}]}})


def test_store_imports_no_heavy_stack() -> None:
    code = (
        "import sys, model_store, model_store.cli\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in "
        "{'torch', 'numpy', 'fastapi', 'training', 'scene_graph', 'onnxruntime'})\n"
        "print(heavy)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "[]"


def test_default_store_root(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("GNET_STORE", raising=False)
    assert default_store_root() == Path("store")
    monkeypatch.setenv("GNET_STORE", str(tmp_path / "elsewhere"))
    assert default_store_root() == tmp_path / "elsewhere"
    assert ModelStore().root == tmp_path / "elsewhere"


# -- integrity ----------------------------------------------------------------------------


@pytest.mark.parametrize("rel", FILES)
def test_flipped_byte_is_caught(store: ModelStore, source: Path, rel: str) -> None:
    folder = store.resolve(publish(store, source).name).path
    flip_byte(folder / rel)
    report = store.verify("maniac", 1)
    assert not report.ok
    assert [(p.kind in ("checksum", "size"), p.file) for p in report.problems] == [(True, rel)]
    with pytest.raises(ChecksumMismatchError, match=re.escape(rel)) as caught:
        store.resolve("maniac", 1, verify=True)
    assert (caught.value.file, caught.value.version) == (rel, 1)
    with pytest.raises(IntegrityError, match=re.escape(rel)):
        store.load("maniac")


def test_missing_file_is_caught(store: ModelStore, source: Path) -> None:
    folder = store.resolve(publish(store, source).name).path
    (folder / "report/plots/confusion.png").unlink()
    report = store.verify("maniac", 1)
    assert [(p.kind, p.file) for p in report.problems] == [
        ("missing", "report/plots/confusion.png")
    ]
    with pytest.raises(MissingFileError, match=re.escape("report/plots/confusion.png")):
        store.load("maniac", 1)


@pytest.mark.parametrize("extra", ["extra.bin", "report/plots/extra.png", "new/folder/x"])
def test_extra_file_is_caught(store: ModelStore, source: Path, extra: str) -> None:
    folder = store.resolve(publish(store, source).name).path
    (folder / extra).parent.mkdir(parents=True, exist_ok=True)
    (folder / extra).write_bytes(b"smuggled")
    report = store.verify("maniac", 1)
    assert [(p.kind, p.file) for p in report.problems] == [("unexpected", extra)]
    with pytest.raises(UnexpectedFileError, match=re.escape(extra)):
        store.load("maniac", 1)


def test_symlinked_file_is_caught(store: ModelStore, source: Path) -> None:
    folder = store.resolve(publish(store, source).name).path
    (folder / "model.onnx").unlink()
    (folder / "model.onnx").symlink_to(source / "model.onnx")  # same bytes, not immutable
    with pytest.raises(UnexpectedFileError, match=r"model\.onnx.*not a regular file"):
        store.load("maniac", 1)


def test_tampered_manifest_is_caught(store: ModelStore, source: Path) -> None:
    folder = store.resolve(publish(store, source).name).path
    path = folder / MANIFEST
    body = json.loads(path.read_text())
    body["metrics"]["test"]["recognition"]["accuracy"] = 0.99
    path.write_text(json.dumps(body, indent=2) + "\n")
    report = store.verify("maniac", 1)
    assert [(p.kind, p.file) for p in report.problems] == [("checksum", MANIFEST)]
    # even a look without re-hashing the files refuses a manifest that was edited
    with pytest.raises(ChecksumMismatchError, match=MANIFEST):
        store.resolve("maniac", 1, verify=False)


def rewrite_manifest(folder: Path, body: dict[str, Any] | str) -> None:
    """Replace manifest.json *and* its digest: a consistent edit only the content check sees."""
    text = body if isinstance(body, str) else json.dumps(body)
    (folder / MANIFEST).write_text(text)
    digest = hashlib.sha256(text.encode()).hexdigest()
    (folder / MANIFEST_DIGEST).write_text(f"{digest}  {MANIFEST}\n")


def test_manifest_that_drops_a_file_is_caught(store: ModelStore, source: Path) -> None:
    folder = store.resolve(publish(store, source).name).path
    body = json.loads((folder / MANIFEST).read_text())
    del body["files"]["encoder.onnx"]
    rewrite_manifest(folder, body)
    with pytest.raises(UnexpectedFileError, match=re.escape("encoder.onnx")):
        store.load("maniac", 1)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda body: "{not json", "does not parse"),
        (lambda body: {**body, "version": 2}, "describes maniac:2"),
        (lambda body: {**body, "extra": True}, "does not parse"),
    ],
)
def test_corrupt_manifest_is_caught(
    store: ModelStore, source: Path, edit: Any, message: str
) -> None:
    folder = store.resolve(publish(store, source).name).path
    rewrite_manifest(folder, edit(json.loads((folder / MANIFEST).read_text())))
    assert any(p.file == MANIFEST for p in store.verify("maniac", 1).problems)
    with pytest.raises(CorruptManifestError, match=message):
        store.resolve("maniac", 1, verify=False)


def test_missing_manifest_digest_is_caught(store: ModelStore, source: Path) -> None:
    folder = store.resolve(publish(store, source).name).path
    (folder / MANIFEST_DIGEST).unlink()
    with pytest.raises(MissingFileError, match=MANIFEST_DIGEST):
        store.load("maniac", 1)


# -- aliases ------------------------------------------------------------------------------


@pytest.fixture
def three(store: ModelStore, tmp_path: Path) -> ModelStore:
    """A store holding maniac versions 1, 2, 3."""
    for seed in range(3):
        publish(store, make_payload(tmp_path / f"run{seed}", seed, {"model.onnx": 100}))
    return store


def test_alias_history_and_point_in_time(three: ModelStore) -> None:
    t0 = datetime.now(UTC)
    first = three.promote("maniac", 1, who="alice@ci")
    t1 = datetime.now(UTC)
    three.promote("maniac", 2, who="bob@laptop")
    t2 = datetime.now(UTC)
    three.set_alias("maniac", "staging", 3)
    three.promote("maniac", 3)
    t3 = datetime.now(UTC)

    assert three.aliases("maniac") == {"production": 3, "staging": 3}
    assert (first.from_, first.to, first.who) == (None, 1, "alice@ci")
    assert three.alias_at("maniac", "production", t0) is None
    assert three.alias_at("maniac", "production", t1) == 1
    assert three.alias_at("maniac", "production", t2) == 2
    assert three.alias_at("maniac", "production", t3) == 3
    assert three.alias_at("maniac", "staging", t1) is None
    assert three.alias_at("maniac", "production", t0 - timedelta(days=365)) is None
    with pytest.raises(ValueError, match="naive"):
        three.alias_at("maniac", "production", datetime.now())

    lines = (three.root / "maniac" / "history.jsonl").read_text().splitlines()
    rows = [json.loads(line) for line in lines]
    assert [list(row) for row in rows] == [["time", "alias", "from", "to", "who"]] * 4
    assert [(r["alias"], r["from"], r["to"]) for r in rows] == [
        ("production", None, 1),
        ("production", 1, 2),
        ("staging", None, 3),
        ("production", 2, 3),
    ]
    assert rows[1]["who"] == "bob@laptop"
    assert "@" in rows[3]["who"]
    assert [e.to for e in three.history("maniac", "production")] == [1, 2, 3]


def test_setting_the_same_version_is_not_logged(three: ModelStore) -> None:
    three.promote("maniac", 2)
    again = three.promote("maniac", 2)
    assert (again.from_, again.to) == (2, 2)
    assert len(three.history("maniac")) == 1


def test_rollback(three: ModelStore) -> None:
    three.promote("maniac", 1)
    three.promote("maniac", 3)
    back = three.rollback("maniac", "production", who="oncall")
    assert (back.from_, back.to, back.who) == (3, 1, "oncall")
    assert three.resolve("maniac").version == 1
    assert [(e.from_, e.to) for e in three.history("maniac")][-1] == (3, 1)
    three.rollback("maniac")  # a rollback is a change, so a second one undoes it
    assert three.aliases("maniac") == {"production": 3}


def test_rollback_refusals(three: ModelStore) -> None:
    with pytest.raises(AliasNotFoundError, match="production"):
        three.rollback("maniac")
    three.promote("maniac", 2)
    with pytest.raises(AliasError, match="no earlier version"):
        three.rollback("maniac")
    assert three.aliases("maniac") == {"production": 2}


def test_rollback_after_removal_restores_it(three: ModelStore) -> None:
    three.promote("maniac", 2)
    three.remove_alias("maniac", "production")
    assert three.aliases("maniac") == {}
    three.rollback("maniac")
    assert three.aliases("maniac") == {"production": 2}


def test_latest_and_default_resolution(three: ModelStore) -> None:
    assert three.resolve("maniac").version == 3  # no production: latest
    assert three.resolve("maniac", alias=LATEST).version == 3
    three.promote("maniac", 1)
    found = three.resolve("maniac")
    assert (found.version, found.alias) == (1, "production")
    assert three.resolve("maniac", alias="latest").version == 3
    with pytest.raises(AliasError, match="latest"):
        three.set_alias("maniac", LATEST, 2)
    with pytest.raises(AliasError, match="latest"):
        three.alias_at("maniac", LATEST, datetime.now(UTC))
    with pytest.raises(AliasNotFoundError, match=r"canary.*production"):
        three.resolve("maniac", alias="canary")
    with pytest.raises(InvalidNameError, match="not both"):
        three.resolve("maniac", 1, "production")


def test_alias_to_missing_version_is_refused(three: ModelStore) -> None:
    with pytest.raises(VersionNotFoundError) as caught:
        three.promote("maniac", 7)
    assert str(caught.value) == "model maniac has no version 7; versions: [1, 2, 3]"
    assert (caught.value.name, caught.value.version) == ("maniac", 7)
    assert three.history("maniac") == []
    with pytest.raises(ModelNotFoundError, match="bert"):
        three.promote("bert", 1)
    assert not (three.root / "bert").exists()


def test_torn_history_line_is_ignored_then_repaired(three: ModelStore) -> None:
    three.promote("maniac", 1)
    history = three.root / "maniac" / "history.jsonl"
    with open(history, "ab") as out:
        out.write(b'{"time": "2026-')  # a crash in the middle of an append
    assert [e.to for e in three.history("maniac")] == [1]
    three.promote("maniac", 2)
    assert [e.to for e in three.history("maniac")] == [1, 2]
    assert history.read_text().count("\n") == 2


def test_corrupt_history_line_is_an_error(three: ModelStore) -> None:
    three.promote("maniac", 1)
    history = three.root / "maniac" / "history.jsonl"
    history.write_text("garbage\n" + history.read_text())
    with pytest.raises(IntegrityError, match=re.escape("history.jsonl line 1")):
        three.history("maniac")


def test_aliases_json_is_healed_from_the_history(three: ModelStore) -> None:
    three.promote("maniac", 1)
    # a crash after the history append but before aliases.json was rewritten
    entry = {"time": "2099-01-01T00:00:00Z", "alias": "production", "from": 1, "to": 2}
    with open(three.root / "maniac" / "history.jsonl", "a") as out:
        out.write(json.dumps({**entry, "who": "crashed"}) + "\n")
    assert three.aliases("maniac") == {"production": 1}
    change = three.promote("maniac", 3)
    assert (change.from_, change.to) == (2, 3)
    assert three.aliases("maniac") == {"production": 3}


# -- names --------------------------------------------------------------------------------

BAD_NAMES = [
    "",
    "../x",
    "a/b",
    "..",
    "a..b",
    ".hidden",
    "-dash",
    "_under",
    "x y",
    "a\\b",
    "tab\t",
    "ünï",
    "a" * 129,
    "maniac:",
    "maniac:3",
]


@pytest.mark.parametrize("bad", BAD_NAMES)
def test_invalid_model_names_are_refused_before_touching_disk(
    store: ModelStore, source: Path, bad: str
) -> None:
    calls = [
        lambda: store.publish(bad, source, **FIELDS),
        lambda: store.resolve(bad),
        lambda: store.load(bad, 1),
        lambda: store.versions(bad),
        lambda: store.aliases(bad),
        lambda: store.history(bad),
        lambda: store.verify(bad, 1),
        lambda: store.set_alias(bad, "production", 1),
        lambda: store.promote(bad, 1),
        lambda: store.rollback(bad),
        lambda: store.delete(bad, 1),
        lambda: store.alias_at(bad, "production", datetime.now(UTC)),
        lambda: Tag(bad),
    ]
    for call in calls:
        with pytest.raises(InvalidNameError, match="invalid"):
            call()
    assert not store.root.exists()


@pytest.mark.parametrize("bad", [*BAD_NAMES, "3", "007"])
def test_invalid_aliases_are_refused(three: ModelStore, bad: str) -> None:
    before = sorted(p.relative_to(three.root) for p in three.root.rglob("*"))
    for call in [
        lambda: three.set_alias("maniac", bad, 1),
        lambda: three.rollback("maniac", bad),
        lambda: three.resolve("maniac", alias=bad),
        lambda: three.alias_at("maniac", bad, datetime.now(UTC)),
    ]:
        with pytest.raises(InvalidNameError):
            call()
    assert sorted(p.relative_to(three.root) for p in three.root.rglob("*")) == before


@pytest.mark.parametrize("bad", [0, -1, True, 1.5, "2"])
def test_invalid_versions_are_refused(three: ModelStore, bad: Any) -> None:
    with pytest.raises(InvalidNameError, match="positive integer"):
        three.resolve("maniac", bad)
    with pytest.raises(InvalidNameError, match="positive integer"):
        three.promote("maniac", bad)


def test_longest_name_is_accepted(store: ModelStore, source: Path) -> None:
    name = "m." + "a" * 126
    assert publish(store, source, name=name).name == name
    assert store.models() == [name]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("maniac", Tag("maniac")),
        ("maniac:3", Tag("maniac", version=3)),
        ("maniac:production", Tag("maniac", alias="production")),
        ("gnet-v2.1_x:latest", Tag("gnet-v2.1_x", alias="latest")),
    ],
)
def test_tag_parse(text: str, expected: Tag) -> None:
    assert Tag.parse(text) == expected
    assert str(Tag.parse(text)) == text


@pytest.mark.parametrize(
    "bad", ["", ":3", "maniac:", "maniac:0", "maniac:-1", "maniac:3:4", "../x:3", "a/b", ".x:1"]
)
def test_tag_parse_refuses(bad: str) -> None:
    with pytest.raises(InvalidNameError):
        Tag.parse(bad)


def test_errors_form_one_hierarchy() -> None:
    assert issubclass(InvalidNameError, ValueError)
    assert issubclass(VersionNotFoundError, NotFoundError)
    assert issubclass(NotFoundError, LookupError)
    for error in (NotFoundError, IntegrityError, AliasError, PublishError, VersionInUseError):
        assert issubclass(error, StoreError)
    for error in (ChecksumMismatchError, MissingFileError, UnexpectedFileError):
        assert issubclass(error, IntegrityError)


# -- delete -------------------------------------------------------------------------------


def test_delete_refuses_an_aliased_version(three: ModelStore) -> None:
    three.promote("maniac", 2)
    three.set_alias("maniac", "staging", 2)
    with pytest.raises(VersionInUseError, match=r"maniac:2.*production, staging"):
        three.delete("maniac", 2)
    assert three.versions("maniac") == [1, 2, 3]
    changes = three.delete("maniac", 2, force=True, who="cleanup")
    assert [(c.alias, c.from_, c.to, c.who) for c in changes] == [
        ("production", 2, None, "cleanup"),
        ("staging", 2, None, "cleanup"),
    ]
    assert three.versions("maniac") == [1, 3]
    assert three.aliases("maniac") == {}
    assert three.resolve("maniac").version == 3
    with pytest.raises(VersionNotFoundError, match=r"versions: \[1, 3\]"):
        three.resolve("maniac", 2)
    assert not list((three.root / STAGING).iterdir())


def test_version_numbers_are_not_reused(three: ModelStore, source: Path) -> None:
    three.delete("maniac", 3)
    assert publish(three, source).version == 4
    for version in (1, 2, 4):
        three.delete("maniac", version)
    assert three.versions("maniac") == []
    with pytest.raises(VersionNotFoundError, match="no versions"):
        three.resolve("maniac")
    assert publish(three, source).version == 5
    with pytest.raises(VersionNotFoundError):
        three.delete("maniac", 4)


def test_version_counter_survives_a_lost_counter_file(three: ModelStore, source: Path) -> None:
    (three.root / "maniac" / "last_version").unlink()
    assert publish(three, source).version == 4  # falls back on the versions present


# -- gc -----------------------------------------------------------------------------------


def test_gc_spares_live_and_recent_folders(store: ModelStore, source: Path) -> None:
    publish(store, source)
    staging = store.root / STAGING
    me = os.getpid()
    alive = staging / f"publish.{host_tag()}.{me}.{process_start(me)}.aaa"
    reused = staging / f"publish.{host_tag()}.{me}.{process_start(me) + 1}.bbb"
    foreign = staging / "publish.otherhost.1.1.ccc"
    for folder in (alive, reused, foreign):
        (folder / "sub").mkdir(parents=True)
        (folder / "sub" / "data.bin").write_bytes(b"x" * 10)
    recent = store.gc()  # default: older than one hour
    assert sorted(recent.kept_recent) == sorted(p.name for p in (alive, reused, foreign))
    assert recent.removed == []
    report = store.gc(older_than=timedelta(0))
    assert report.kept_alive == [alive.name]
    assert sorted(report.removed) == sorted(
        [reused.name, foreign.name]
    )  # pid reused; no way to tell
    assert [p.name for p in staging.iterdir()] == [alive.name]
    assert store.verify("maniac", 1).ok
