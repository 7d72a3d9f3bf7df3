"""``aliases_from_history``: the alias map a store's history replays to, asked when the
alias map itself is garbled (issue 35) — on the folder store, on SeaweedFS, and through
the verified cache; and the garbage an S3 alias object may hold, refused as such.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from model_store import PRODUCTION, IntegrityError, Store
from model_store._cache import CachingStore
from model_store._s3_aliases import history_key
from model_store._s3_store import S3Store
from tests.store_backends import Backend, S3Backend
from tests.test_model_store import backend, make_payload, publish

__all__ = ["backend"]  # the fixture, parametrized over the folder and S3 backends

ALIASES = "maniac/aliases.json"


@pytest.fixture
def two(backend: Backend, tmp_path: Path) -> Store:
    """maniac versions 1 and 2."""
    store = backend.new()
    for seed in range(2):
        publish(store, make_payload(tmp_path / f"run{seed}", seed, {"model.onnx": 100}))
    return store


def test_the_history_answers_what_a_garbled_alias_map_lost(
    backend: Backend, two: Store, tmp_path: Path
) -> None:
    assert two.aliases_from_history("maniac") == {}  # never set: nothing to replay
    two.promote("maniac", 1)
    two.set_alias("maniac", "staging", 2)
    two.promote("maniac", 2)
    two.rollback("maniac")  # production back to 1
    two.remove_alias("maniac", "staging")
    two.set_alias("maniac", "canary", 2)
    expected = {"canary": 2, PRODUCTION: 1}
    assert two.aliases("maniac") == expected
    backend.put(two, ALIASES, b"garbage {")
    with pytest.raises(IntegrityError, match=r"aliases\.json"):
        two.aliases("maniac")
    assert two.aliases_from_history("maniac") == expected
    cached = CachingStore(two, tmp_path / "cache")
    assert cached.aliases_from_history("maniac") == expected  # delegated to its source


def test_a_history_that_cannot_be_read_either_is_an_integrity_error(
    backend: Backend, two: Store
) -> None:
    two.promote("maniac", 1)
    two.promote("maniac", 2)
    if isinstance(backend, S3Backend):
        backend.put(two, history_key("maniac", 1), b"garbage")
    else:
        history = backend.get(two, "maniac/history.jsonl")
        assert history is not None
        backend.put(two, "maniac/history.jsonl", b"garbage\n" + history)
    with pytest.raises(IntegrityError, match="history"):  # S3, before: pydantic's error
        two.history("maniac")
    backend.put(two, ALIASES, b"garbage {")
    with pytest.raises(IntegrityError, match="history"):
        two.aliases_from_history("maniac")


@pytest.mark.parametrize("backend", ["s3"], indirect=True)
def test_the_s3_history_is_found_by_exact_keys_at_every_length(
    backend: Backend, two: Store
) -> None:
    """The last seq, probed by doubling then halving, across the powers of two."""
    assert isinstance(two, S3Store)
    assert two._last_seq("maniac") == 0
    for n in range(1, 19):
        two.promote("maniac", 1 + n % 2)  # 2, 1, 2, …: each one a change
        assert two._last_seq("maniac") == n
    backend.put(two, ALIASES, b"[" * 100_000)
    assert two.aliases_from_history("maniac") == {PRODUCTION: 1}


@pytest.mark.parametrize("backend", ["s3"], indirect=True)
@pytest.mark.parametrize(
    "body",
    [b"[" * 100_000, b'{"seq": 1e999, "aliases": {}}', b"\xff\xfe", b"[]", b'{"seq": 1}'],
    ids=["nested", "seq-inf", "not-utf8", "a-list", "no-aliases"],
)
def test_any_garbage_in_the_s3_alias_object_is_an_integrity_error(
    backend: Backend, two: Store, body: bytes
) -> None:
    """Before, a deeply nested one raised RecursionError and an infinite seq OverflowError,
    which stopped every caller (the service's refresh of every model after it)."""
    two.promote("maniac", 1)
    backend.put(two, ALIASES, body)
    with pytest.raises(IntegrityError, match=r"aliases\.json is not a valid alias object"):
        two.aliases("maniac")
    with pytest.raises(IntegrityError, match=r"aliases\.json is not a valid alias object"):
        two.promote("maniac", 2)
    assert two.aliases_from_history("maniac") == {PRODUCTION: 1}
