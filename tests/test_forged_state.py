"""Issue 27, item 7: state tokens written by someone who knows the sequence key.

The token is authentic (sealed under the server's own ``GNET_SEQUENCE_KEY``), but what it
carries is the forger's: a state tensor of 4 floats, a null tensor, one that decodes to
nothing, all NaN, ``"steps": 999`` beside more keyframes than a window keeps, ``"iat":
NaN``. Against a real ``gnet serve`` with a temporal model (which keeps a state tensor)
and the windowed GNet (which keeps none), each is a 422 ``invalid_state`` naming
``state``, never a 500, over REST and the WebSocket.
"""

from __future__ import annotations

import base64
import json
import secrets
import shutil
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from websockets.sync.client import connect

from model_store import ModelStore
from service.sequences.tokens import StateTokens, pack, unpack
from tests.service_fixtures import Server, error_of, trained_store
from tests.temporal_fixtures import publish_temporal, small_temporal
from training.data.maniac import load_split, maniac_spec

__all__ = ["trained_store"]

pytestmark = pytest.mark.slow

KEY = "forged-state-test-key-0123456789abcdef"
CALLER = "peer:127.0.0.1"


def _b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode("ascii")


def forge(document: dict[str, Any], tail: bytes = b"") -> str:
    """A token of ``document`` and the tensor bytes ``tail`` after it, sealed exactly as
    the server seals one under ``KEY``."""
    tokens = StateTokens([KEY.encode()])
    key_id = next(iter(tokens._ciphers))
    nonce = secrets.token_bytes(12)
    plain = pack(document, tail)  # NaN stays NaN
    sealed = tokens._ciphers[key_id].encrypt(nonce, zlib.compress(plain), None)
    return "g3." + _b64(key_id + nonce + sealed)


def whole(values: np.ndarray | bytes) -> tuple[dict[str, Any], bytes]:
    """A tensor field carrying these values (or bytes) whole."""
    raw = values if isinstance(values, bytes) else values.astype("<f4").tobytes()
    return {"size": len(raw) // 4, "changed": None}, raw


@pytest.fixture(scope="module")
def server(
    trained_store: Path, tmp_path_factory: pytest.TempPathFactory, data_root: Path
) -> Iterator[Server]:
    root = tmp_path_factory.mktemp("forged")
    shutil.copytree(trained_store / "maniac", root / "maniac")
    spec = maniac_spec(position_features=True, relation_changes=True)
    demos = [d.sequence for d in load_split(data_root / "maniac", "test")][:4]
    publish_temporal(ModelStore(root), small_temporal(spec, seed=0), spec, demos, data_root)
    started = Server(root, models="maniac,temporal", sequence_key=KEY)
    try:
        yield started
    finally:
        started.stop()


@pytest.fixture(scope="module")
def keyframe(data_root: Path) -> dict[str, Any]:
    demo = load_split(data_root / "maniac", "test")[0].sequence
    return dict(demo.model_dump(mode="json", exclude_none=True)["keyframes"][0])


def _genuine(server: Server, model: str, keyframe: dict[str, Any]) -> dict[str, Any]:
    """The document of a token the server issued (decoded here with the shared key)."""
    body = {"keyframes": [keyframe], "start": True}
    answer = httpx.post(f"{server.url}/v1/models/{model}/sequences/real", json=body, timeout=60)
    assert answer.status_code == 200, answer.text
    raw = base64.urlsafe_b64decode(answer.json()["state"][3:] + "==")
    tokens = StateTokens([KEY.encode()])
    cipher = tokens._ciphers[raw[:4]]
    document, tail = unpack(zlib.decompress(cipher.decrypt(raw[4:16], raw[16:], None)))
    assert document["caller"] == CALLER
    return {**document, "tail": tail}


def _forgeries(
    genuine: dict[str, Any], keyframe: dict[str, Any]
) -> dict[str, tuple[dict[str, Any], bytes]]:
    """Each forged document beside its tensor bytes; the genuine one's tensor is its
    changes from the model's initial state (a chain or temporal model's state)."""
    fields = {k: v for k, v in genuine.items() if k != "tail"}
    tail = genuine["tail"]
    size = fields["tensor"]["size"] if fields["tensor"] else 8

    def tensor(field: Any, raw: bytes) -> tuple[dict[str, Any], bytes]:
        return {**fields, "tensor": field}, raw

    changes = {"size": size, "changed": 1}
    return {
        "four floats": tensor(*whole(np.ones(4))),
        "a null tensor": tensor(None, b""),
        "a tensor of nothing": tensor(*whole(b"")),
        "a tensor of 3 bytes": tensor(*whole(b"abc")),
        "all NaN": tensor(*whole(np.full(size, np.nan))),
        "a change past its end": tensor(changes, np.array([size], "<u4").tobytes() + b"\0" * 4),
        "a NaN change": tensor(
            changes, np.array([0], "<u4").tobytes() + np.array([np.nan], "<f4").tobytes()
        ),
        "changes out of order": tensor(
            {"size": size, "changed": 2},
            np.array([3, 1], "<u4").tobytes() + np.zeros(2, "<f4").tobytes(),
        ),
        "a size not the model's": tensor({"size": size + 1, "changed": 0}, b""),
        "steps 999 and 12 keyframes": (
            {**fields, "steps": 999, "keyframes": [keyframe] * 12},
            tail,
        ),
        "steps below the keyframes kept": ({**fields, "steps": 0, "keyframes": [keyframe]}, tail),
        "negative steps": ({**fields, "steps": -5}, tail),
        "steps as text": ({**fields, "steps": "999"}, tail),
        "iat NaN": ({**fields, "iat": float("nan")}, tail),
        "iat infinite": ({**fields, "iat": float("inf")}, tail),
        "version 0": ({**fields, "version": 0}, tail),
    }


@pytest.mark.parametrize("model", ["temporal", "maniac"])
def test_7_every_forged_state_is_a_422_naming_state(
    server: Server, model: str, keyframe: dict[str, Any]
) -> None:
    genuine = _genuine(server, model, keyframe)
    url = f"{server.url}/v1/models/{model}/sequences/real"
    statuses = {}
    for case, (document, tail) in _forgeries(genuine, keyframe).items():
        if model == "maniac" and case in ("a null tensor", "a tensor of nothing"):
            continue  # a windowed model's state has no tensor: these are its genuine state
        body = {"keyframes": [keyframe], "start": True, "state": forge(document, tail)}
        response = httpx.post(url, json=body, timeout=60)
        statuses[case] = response.status_code
        if response.status_code == 422:
            detail = error_of(response)
            assert detail["code"] == "invalid_state" and detail["field"] == "state", detail
    assert set(statuses.values()) == {422}, statuses
    # the genuine document, sealed the same way, still resumes: the forge is faithful
    fields = {k: v for k, v in genuine.items() if k != "tail"}
    body = {"keyframes": [keyframe], "start": True, "state": forge(fields, genuine["tail"])}
    resumed = httpx.post(url, json=body, timeout=60)
    assert resumed.status_code == 200 and resumed.json()["step"] == 2, resumed.text


def test_7_a_forged_state_over_the_websocket_is_an_error_message(
    server: Server, keyframe: dict[str, Any]
) -> None:
    genuine = _genuine(server, "temporal", keyframe)
    field, raw = whole(np.ones(4))
    fields = {k: v for k, v in genuine.items() if k != "tail"}
    forged = forge({**fields, "tensor": field}, raw)
    with connect(server.url.replace("http://", "ws://") + "/v1/models/temporal/stream") as ws:
        ws.send(json.dumps({"control": "resume", "state": forged}))
        reply = json.loads(ws.recv(timeout=30))
        assert reply["detail"]["code"] == "invalid_state", reply
        assert reply["detail"]["field"] == "state"
        ws.send(json.dumps(keyframe))  # the stream carries on, from the start
        assert json.loads(ws.recv(timeout=30))["step"] == 1
