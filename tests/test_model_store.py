"""The model store in one process: publish/resolve, integrity, aliases, names, delete, gc.

Every test that is about the store's guarantees runs on both backends (the
``backend`` fixture: a folder, and a bucket of a real SeaweedFS server);
damage is done through the backend's raw object access, never by editing a
folder behind the test's back. Tests of one backend's own layout (the
folder's history file, staging folders; S3's alias object) say so. The
multi-process guarantees (concurrent publishers, SIGKILL at random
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
    Store,
    StoreError,
    Tag,
    UnexpectedFileError,
    VersionInUseError,
    VersionNotFoundError,
    default_store_root,
    open_store,
)
from model_store._staging import STAGING, host_tag, process_start
from tests.store_backends import Backend, FolderBackend, S3Backend, flipped, version_key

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


def publish(store: Store, source: Path, name: str = "maniac", **overrides: Any) -> Manifest:
    return store.publish(name, source, **{**FIELDS, **overrides})


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(params=["folder", "s3"])
def backend(request: pytest.FixtureRequest, tmp_path: Path) -> Backend:
    """The folder store, and the S3 store on the session's SeaweedFS server."""
    if request.param == "folder":
        return FolderBackend(tmp_path)
    request.getfixturevalue("seaweedfs")
    return S3Backend()


@pytest.fixture
def store(backend: Backend) -> Store:
    return backend.new()


@pytest.fixture
def folder_store(tmp_path: Path) -> ModelStore:
    """The folder store alone, for tests of its own on-disk layout."""
    return ModelStore(tmp_path / "store")


@pytest.fixture
def source(tmp_path: Path) -> Path:
    return make_payload(tmp_path / "run")


def flip(backend: Backend, store: Store, key: str) -> None:
    """Change one byte of one stored object, through the backend."""
    data = backend.get(store, key)
    assert data is not None, key
    backend.put(store, key, flipped(data))


# -- publish and resolve -----------------------------------------------------------------


def test_publish_and_resolve_round_trip(backend: Backend, store: Store, source: Path) -> None:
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
    assert found.location == f"{store.url}/maniac/versions/1"
    assert found.alias == LATEST
    for rel in FILES:
        assert store.read_bytes(found, rel) == (source / rel).read_bytes()
    raw = backend.get(store, version_key("maniac", 1, MANIFEST))
    assert raw is not None
    on_disk = json.loads(raw)
    assert Manifest.model_validate(on_disk) == manifest
    assert on_disk["created_at"].endswith("Z")
    digest = backend.get(store, version_key("maniac", 1, MANIFEST_DIGEST))
    assert digest is not None and digest.split()[0].decode() == hashlib.sha256(raw).hexdigest()
    assert store.verify("maniac", 1).ok
    assert store.models() == ["maniac"]
    assert store.versions("maniac") == [1]
    assert backend.leftovers(store) == []


def test_publish_from_a_mapping(store: Store, source: Path) -> None:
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
    assert store.read_bytes(found, "m.onnx") == (source / "model.onnx").read_bytes()


def test_resolved_file_refuses_unlisted_paths(store: Store, source: Path) -> None:
    found = store.resolve(publish(store, source).name, 1)
    with pytest.raises(FileNotListedError, match=re.escape("nope.onnx")):
        store.read_bytes(found, "nope.onnx")
    for bad in ("../aliases.json", "/etc/passwd", "report/../model.onnx", "../../x/claims/1"):
        with pytest.raises(InvalidNameError):
            store.read_bytes(found, bad)
    with pytest.raises(FileNotListedError):
        store.read_bytes(found, MANIFEST)


def test_read_bytes_hashes_as_it_reads(backend: Backend, store: Store, source: Path) -> None:
    found = store.load(publish(store, source).name, 1)  # verified ...
    flip(backend, store, version_key("maniac", 1, "model.onnx"))  # ... then changed
    with pytest.raises(ChecksumMismatchError, match=r"model\.onnx.*as read"):
        store.read_bytes(found, "model.onnx")
    assert store.read_bytes(found, "encoder.onnx") == (source / "encoder.onnx").read_bytes()


def test_versions_increase_and_resolve_by_number(store: Store, tmp_path: Path) -> None:
    for seed in range(3):
        publish(store, make_payload(tmp_path / f"run{seed}", seed))
    assert store.versions("maniac") == [1, 2, 3]
    assert store.resolve("maniac").version == 3
    second = store.resolve("maniac", 2)
    assert store.read_bytes(second, "model.onnx") == (tmp_path / "run1/model.onnx").read_bytes()


def test_exact_keys_model_1_is_not_model_10(store: Store, tmp_path: Path) -> None:
    """kserve#3776: a prefix match on ``model-1`` also finds ``model-10``. Not here."""
    publish(store, make_payload(tmp_path / "a", 1), name="model-10")
    assert store.models() == ["model-10"]
    with pytest.raises(ModelNotFoundError, match="model-1'"):
        store.versions("model-1")
    publish(store, make_payload(tmp_path / "b", 2), name="model-1")
    assert store.models() == ["model-1", "model-10"]
    assert store.load("model-1").manifest.name == "model-1"
    for seed in range(9):  # versions 2 .. 10 of model-1
        publish(store, make_payload(tmp_path / f"c{seed}", seed, {"m.onnx": 10}), name="model-1")
    assert store.versions("model-1") == list(range(1, 11))
    store.delete("model-1", 1)
    assert store.versions("model-1") == list(range(2, 11))
    with pytest.raises(VersionNotFoundError):
        store.resolve("model-1", 1)
    assert store.resolve("model-1", 10).version == 10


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
    backend: Backend, store: Store, source: Path, files: dict[str, str], error: type, message: str
) -> None:
    with pytest.raises(error, match=message):
        store.publish("maniac", {k: source / v for k, v in files.items()}, **FIELDS)
    assert backend.keys(store) == []


def test_publish_refuses_bad_manifest_fields(backend: Backend, store: Store, source: Path) -> None:
    with pytest.raises(PublishError, match="classes"):
        publish(store, source, classes={"recognition": "not a list"})
    with pytest.raises(PublishError, match="data_fingerprint"):
        publish(store, source, data_fingerprint=None)
    assert backend.keys(store) == []


def test_manifest_forbids_unknown_fields(folder_store: ModelStore, source: Path) -> None:
    store = folder_store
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
    assert isinstance(open_store(tmp_path / "x"), ModelStore)
    with pytest.raises(InvalidNameError, match="unsupported store URL"):
        open_store("gs://bucket/x")
    for bad in ("s3://", "s3://A_B/x", "s3://bucket/../x", "s3://bucket/a//b"):
        with pytest.raises(InvalidNameError, match="store URL"):
            open_store(bad)
    monkeypatch.delenv("GNET_STORE", raising=False)
    assert default_store_root() == Path("store")
    monkeypatch.setenv("GNET_STORE", str(tmp_path / "elsewhere"))
    assert default_store_root() == tmp_path / "elsewhere"
    assert ModelStore().root == tmp_path / "elsewhere"


# -- integrity ----------------------------------------------------------------------------


@pytest.mark.parametrize("rel", FILES)
def test_flipped_byte_is_caught(backend: Backend, store: Store, source: Path, rel: str) -> None:
    publish(store, source)
    flip(backend, store, version_key("maniac", 1, rel))
    report = store.verify("maniac", 1)
    assert not report.ok
    assert [(p.kind in ("checksum", "size"), p.file) for p in report.problems] == [(True, rel)]
    with pytest.raises(ChecksumMismatchError, match=re.escape(rel)) as caught:
        store.resolve("maniac", 1, verify=True)
    assert (caught.value.file, caught.value.version) == (rel, 1)
    with pytest.raises(IntegrityError, match=re.escape(rel)):
        store.load("maniac")


def test_flipped_manifest_byte_is_caught(backend: Backend, store: Store, source: Path) -> None:
    publish(store, source)
    for own in (MANIFEST, MANIFEST_DIGEST):
        key = version_key("maniac", 1, own)
        original = backend.get(store, key)
        assert original is not None
        flip(backend, store, key)
        assert not store.verify("maniac", 1).ok
        with pytest.raises(IntegrityError):
            store.load("maniac", 1)
        backend.put(store, key, original)
    assert store.verify("maniac", 1).ok


def test_missing_file_is_caught(backend: Backend, store: Store, source: Path) -> None:
    publish(store, source)
    backend.delete(store, version_key("maniac", 1, "report/plots/confusion.png"))
    report = store.verify("maniac", 1)
    assert [(p.kind, p.file) for p in report.problems] == [
        ("missing", "report/plots/confusion.png")
    ]
    with pytest.raises(MissingFileError, match=re.escape("report/plots/confusion.png")):
        store.load("maniac", 1)


@pytest.mark.parametrize("extra", ["extra.bin", "report/plots/extra.png", "new/folder/x"])
def test_extra_file_is_caught(backend: Backend, store: Store, source: Path, extra: str) -> None:
    publish(store, source)
    backend.put(store, version_key("maniac", 1, extra), b"smuggled")
    report = store.verify("maniac", 1)
    assert [(p.kind, p.file) for p in report.problems] == [("unexpected", extra)]
    with pytest.raises(UnexpectedFileError, match=re.escape(extra)):
        store.load("maniac", 1)


def test_symlinked_file_is_caught(folder_store: ModelStore, source: Path) -> None:
    store = folder_store
    folder = store.resolve(publish(store, source).name).path
    assert folder is not None
    (folder / "model.onnx").unlink()
    (folder / "model.onnx").symlink_to(source / "model.onnx")  # same bytes, not immutable
    with pytest.raises(UnexpectedFileError, match=r"model\.onnx.*not a regular file"):
        store.load("maniac", 1)


def test_tampered_manifest_is_caught(backend: Backend, store: Store, source: Path) -> None:
    publish(store, source)
    key = version_key("maniac", 1, MANIFEST)
    body = json.loads(backend.get(store, key) or b"")
    body["metrics"]["test"]["recognition"]["accuracy"] = 0.99
    backend.put(store, key, (json.dumps(body, indent=2) + "\n").encode())
    report = store.verify("maniac", 1)
    assert [(p.kind, p.file) for p in report.problems] == [("checksum", MANIFEST)]
    # even a look without re-hashing the files refuses a manifest that was edited
    with pytest.raises(ChecksumMismatchError, match=MANIFEST):
        store.resolve("maniac", 1, verify=False)


def read_manifest_body(backend: Backend, store: Store) -> dict[str, Any]:
    raw = backend.get(store, version_key("maniac", 1, MANIFEST))
    assert raw is not None
    body: dict[str, Any] = json.loads(raw)
    return body


def rewrite_manifest(backend: Backend, store: Store, body: dict[str, Any] | str) -> None:
    """Replace manifest.json *and* its digest: a consistent edit only the content check sees."""
    text = body if isinstance(body, str) else json.dumps(body)
    backend.put(store, version_key("maniac", 1, MANIFEST), text.encode())
    digest = hashlib.sha256(text.encode()).hexdigest()
    backend.put(
        store, version_key("maniac", 1, MANIFEST_DIGEST), f"{digest}  {MANIFEST}\n".encode()
    )


def test_manifest_that_drops_a_file_is_caught(backend: Backend, store: Store, source: Path) -> None:
    publish(store, source)
    body = read_manifest_body(backend, store)
    del body["files"]["encoder.onnx"]
    rewrite_manifest(backend, store, body)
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
    backend: Backend, store: Store, source: Path, edit: Any, message: str
) -> None:
    publish(store, source)
    rewrite_manifest(backend, store, edit(read_manifest_body(backend, store)))
    assert any(p.file == MANIFEST for p in store.verify("maniac", 1).problems)
    with pytest.raises(CorruptManifestError, match=message):
        store.resolve("maniac", 1, verify=False)


def test_missing_manifest_digest_is_caught(backend: Backend, store: Store, source: Path) -> None:
    publish(store, source)
    backend.delete(store, version_key("maniac", 1, MANIFEST_DIGEST))
    with pytest.raises(MissingFileError, match=MANIFEST_DIGEST):
        store.load("maniac", 1)


# -- aliases ------------------------------------------------------------------------------


@pytest.fixture
def three(store: Store, tmp_path: Path) -> Store:
    """A store holding maniac versions 1, 2, 3."""
    for seed in range(3):
        publish(store, make_payload(tmp_path / f"run{seed}", seed, {"model.onnx": 100}))
    return store


def test_alias_history_and_point_in_time(three: Store) -> None:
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

    rows = [e.to_dict() for e in three.history("maniac")]
    assert [list(row) for row in rows] == [["time", "alias", "from", "to", "who"]] * 4
    assert [(r["alias"], r["from"], r["to"]) for r in rows] == [
        ("production", None, 1),
        ("production", 1, 2),
        ("staging", None, 3),
        ("production", 2, 3),
    ]
    assert rows[1]["who"] == "bob@laptop"
    assert "@" in str(rows[3]["who"])
    assert [e.to for e in three.history("maniac", "production")] == [1, 2, 3]


def test_setting_the_same_version_is_not_logged(three: Store) -> None:
    three.promote("maniac", 2)
    again = three.promote("maniac", 2)
    assert (again.from_, again.to) == (2, 2)
    assert len(three.history("maniac")) == 1


def test_rollback(three: Store) -> None:
    three.promote("maniac", 1)
    three.promote("maniac", 3)
    back = three.rollback("maniac", "production", who="oncall")
    assert (back.from_, back.to, back.who) == (3, 1, "oncall")
    assert three.resolve("maniac").version == 1
    assert [(e.from_, e.to) for e in three.history("maniac")][-1] == (3, 1)
    three.rollback("maniac")  # a rollback is a change, so a second one undoes it
    assert three.aliases("maniac") == {"production": 3}


def test_rollback_refusals(three: Store) -> None:
    with pytest.raises(AliasNotFoundError, match="production"):
        three.rollback("maniac")
    three.promote("maniac", 2)
    with pytest.raises(AliasError, match="no earlier version"):
        three.rollback("maniac")
    assert three.aliases("maniac") == {"production": 2}


def test_rollback_after_removal_restores_it(three: Store) -> None:
    three.promote("maniac", 2)
    three.remove_alias("maniac", "production")
    assert three.aliases("maniac") == {}
    three.rollback("maniac")
    assert three.aliases("maniac") == {"production": 2}


def test_latest_and_default_resolution(three: Store) -> None:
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


def test_alias_to_corrupt_version_is_refused(backend: Backend, three: Store) -> None:
    """The folder-store defect: promote and rollback verify their target first."""
    three.promote("maniac", 1)
    three.promote("maniac", 2)
    flip(backend, three, version_key("maniac", 3, "model.onnx"))
    with pytest.raises(ChecksumMismatchError, match=r"maniac:3: model\.onnx"):
        three.promote("maniac", 3)
    flip(backend, three, version_key("maniac", 1, "model.onnx"))
    with pytest.raises(ChecksumMismatchError, match=r"maniac:1: model\.onnx"):
        three.rollback("maniac")
    assert three.aliases("maniac") == {"production": 2}
    assert [e.to for e in three.history("maniac")] == [1, 2]


def test_alias_to_missing_version_is_refused(backend: Backend, three: Store) -> None:
    with pytest.raises(VersionNotFoundError) as caught:
        three.promote("maniac", 7)
    assert str(caught.value) == "model maniac has no version 7; versions: [1, 2, 3]"
    assert (caught.value.name, caught.value.version) == ("maniac", 7)
    assert three.history("maniac") == []
    with pytest.raises(ModelNotFoundError, match="bert"):
        three.promote("bert", 1)
    assert not [k for k in backend.keys(three) if k.startswith("bert")]


def test_torn_history_line_is_ignored_then_repaired(folder_store: ModelStore, source: Path) -> None:
    three = folder_store
    publish(three, source)
    publish(three, source)
    three.promote("maniac", 1)
    history = three.root / "maniac" / "history.jsonl"
    with open(history, "ab") as out:
        out.write(b'{"time": "2026-')  # a crash in the middle of an append
    assert [e.to for e in three.history("maniac")] == [1]
    three.promote("maniac", 2)
    assert [e.to for e in three.history("maniac")] == [1, 2]
    assert history.read_text().count("\n") == 2


def test_corrupt_history_line_is_an_error(folder_store: ModelStore, source: Path) -> None:
    three = folder_store
    publish(three, source)
    three.promote("maniac", 1)
    history = three.root / "maniac" / "history.jsonl"
    history.write_text("garbage\n" + history.read_text())
    with pytest.raises(IntegrityError, match=re.escape("history.jsonl line 1")):
        three.history("maniac")


def test_aliases_json_is_healed_from_the_history(folder_store: ModelStore, tmp_path: Path) -> None:
    three = folder_store
    for seed in range(3):
        publish(three, make_payload(tmp_path / f"run{seed}", seed, {"model.onnx": 100}))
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
    backend: Backend, store: Store, source: Path, bad: str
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
    assert backend.keys(store) == []


@pytest.mark.parametrize("bad", [*BAD_NAMES, "3", "007"])
def test_invalid_aliases_are_refused(backend: Backend, three: Store, bad: str) -> None:
    before = backend.keys(three)
    for call in [
        lambda: three.set_alias("maniac", bad, 1),
        lambda: three.rollback("maniac", bad),
        lambda: three.resolve("maniac", alias=bad),
        lambda: three.alias_at("maniac", bad, datetime.now(UTC)),
    ]:
        with pytest.raises(InvalidNameError):
            call()
    assert backend.keys(three) == before


@pytest.mark.parametrize("bad", [0, -1, True, 1.5, "2"])
def test_invalid_versions_are_refused(three: Store, bad: Any) -> None:
    with pytest.raises(InvalidNameError, match="positive integer"):
        three.resolve("maniac", bad)
    with pytest.raises(InvalidNameError, match="positive integer"):
        three.promote("maniac", bad)


def test_longest_name_is_accepted(store: Store, source: Path) -> None:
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


def test_delete_refuses_an_aliased_version(backend: Backend, three: Store) -> None:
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
    assert backend.leftovers(three) == []
    assert not [k for k in backend.keys(three) if k.startswith("maniac/versions/2/")]


def test_version_numbers_are_not_reused(three: Store, source: Path) -> None:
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


def test_version_counter_survives_a_lost_counter_file(
    folder_store: ModelStore, source: Path
) -> None:
    three = folder_store
    for _ in range(3):
        publish(three, source)
    (three.root / "maniac" / "last_version").unlink()
    assert publish(three, source).version == 4  # falls back on the versions present


# -- gc -----------------------------------------------------------------------------------


def test_gc_spares_live_and_recent_folders(folder_store: ModelStore, source: Path) -> None:
    store = folder_store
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
