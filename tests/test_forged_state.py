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


def forge(document: dict[str, Any]) -> str:
    """A token of ``document`` (its ``tensor`` base64, or None), sealed exactly as the
    server seals one under ``KEY``."""
    tokens = StateTokens([KEY.encode()])
    key_id = next(iter(tokens._ciphers))
    nonce = secrets.token_bytes(12)
    fields = {k: v for k, v in document.items() if k != "tensor"}
    tensor = document["tensor"]
    plain = pack(fields, None if tensor is None else _unb64(tensor))  # NaN stays NaN
    sealed = tokens._ciphers[key_id].encrypt(nonce, zlib.compress(plain), None)
    return "g3." + _b64(key_id + nonce + sealed)


def _unb64(text: str) -> bytes:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))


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
    document = unpack(zlib.decompress(cipher.decrypt(raw[4:16], raw[16:], None)))
    assert document["caller"] == CALLER
    if document["tensor"] is not None:
        document["tensor"] = _b64(document["tensor"])
    return document


def _forgeries(genuine: dict[str, Any], keyframe: dict[str, Any]) -> dict[str, dict[str, Any]]:
    size = len(base64.urlsafe_b64decode(genuine["tensor"] + "==")) // 4 if genuine["tensor"] else 8
    nan = _b64(np.full(size, np.nan, dtype="<f4").tobytes())
    return {
        "four floats": {**genuine, "tensor": _b64(np.ones(4, dtype="<f4").tobytes())},
        "a null tensor": {**genuine, "tensor": None},
        "a tensor of nothing": {**genuine, "tensor": ""},
        "a tensor of 3 bytes": {**genuine, "tensor": _b64(b"abc")},
        "all NaN": {**genuine, "tensor": nan},
        "steps 999 and 12 keyframes": {**genuine, "steps": 999, "keyframes": [keyframe] * 12},
        "steps below the keyframes kept": {**genuine, "steps": 0, "keyframes": [keyframe]},
        "negative steps": {**genuine, "steps": -5},
        "steps as text": {**genuine, "steps": "999"},
        "iat NaN": {**genuine, "iat": float("nan")},
        "iat infinite": {**genuine, "iat": float("inf")},
        "version 0": {**genuine, "version": 0},
    }


@pytest.mark.parametrize("model", ["temporal", "maniac"])
def test_7_every_forged_state_is_a_422_naming_state(
    server: Server, model: str, keyframe: dict[str, Any]
) -> None:
    genuine = _genuine(server, model, keyframe)
    url = f"{server.url}/v1/models/{model}/sequences/real"
    statuses = {}
    for case, document in _forgeries(genuine, keyframe).items():
        if model == "maniac" and case in ("a null tensor", "a tensor of nothing"):
            continue  # a windowed model's state has no tensor: these are its genuine state
        body = {"keyframes": [keyframe], "start": True, "state": forge(document)}
        response = httpx.post(url, json=body, timeout=60)
        statuses[case] = response.status_code
        if response.status_code == 422:
            detail = error_of(response)
            assert detail["code"] == "invalid_state" and detail["field"] == "state", detail
    assert set(statuses.values()) == {422}, statuses
    # the genuine document, sealed the same way, still resumes: the forge is faithful
    body = {"keyframes": [keyframe], "start": True, "state": forge(genuine)}
    resumed = httpx.post(url, json=body, timeout=60)
    assert resumed.status_code == 200 and resumed.json()["step"] == 2, resumed.text


def test_7_a_forged_state_over_the_websocket_is_an_error_message(
    server: Server, keyframe: dict[str, Any]
) -> None:
    genuine = _genuine(server, "temporal", keyframe)
    forged = forge({**genuine, "tensor": _b64(np.ones(4, dtype="<f4").tobytes())})
    with connect(server.url.replace("http://", "ws://") + "/v1/models/temporal/stream") as ws:
        ws.send(json.dumps({"control": "resume", "state": forged}))
        reply = json.loads(ws.recv(timeout=30))
        assert reply["detail"]["code"] == "invalid_state", reply
        assert reply["detail"]["field"] == "state"
        ws.send(json.dumps(keyframe))  # the stream carries on, from the start
        assert json.loads(ws.recv(timeout=30))["step"] == 1
