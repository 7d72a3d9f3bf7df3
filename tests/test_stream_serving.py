"""A robot's day in miniature: 10,000 keyframes of MANIAC test demos chained (each demo's
tracks new) streamed to a real ``gnet serve`` over v1 REST and the WebSocket, through the
stream model (a chain model that lets go, published as any chain model is).

Every step is answered; the state keeps its size; the state token stays within 2 % of the
largest it was over the first pass through the 16 demos (the same scenes again: the token is
the state compressed, so its size follows what the scene holds; what still grows is the
width of the track ids and step counts it carries, a few dozen characters over 10,000
keyframes); the server's memory grows by less than 5 MB between keyframe 1,000 and 10,000.
(The per-step time is a benchmark's: benchmarks/chain_step.py.)
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.sync.client import connect

from model_store import ModelStore
from tests.service_fixtures import Server
from training.data.maniac import ACTIONS, load_maniac
from training.families.chain import CHAIN_DEFAULT, chain_spec, fit, publish_chain
from training.families.stream import STREAM_OPTIONS
from training.streams.chained import chain_demos

pytestmark = pytest.mark.slow
LENGTH = 10_000
MB = 1024 * 1024


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> Iterator[dict[str, Any]]:
    sequences = load_maniac(data_root)
    recipe = CHAIN_DEFAULT.with_overrides(**STREAM_OPTIONS).with_overrides(
        trees=10, training_streams=4
    )
    trained = fit(recipe, chain_spec(recipe), list(ACTIONS), sequences["training"], seed=0)
    store = ModelStore(tmp_path_factory.mktemp("stream-store"))
    publish_chain(
        store,
        "stream",
        trained,
        sequences,
        {"splits": {}},
        data_root,
        tmp_path_factory.mktemp("stream-report"),
        alias="production",
    )
    demos = list(itertools.islice(itertools.cycle(sequences["test"]), 500))
    frames = chain_demos("day", demos, "cut", ("Hand", "Arm", "Body")).sequence.keyframes
    assert len(frames) >= LENGTH
    keyframes = [k.model_dump(mode="json") for k in frames[:LENGTH]]
    first_pass = sum(len(d.sequence.keyframes) for d in sequences["test"])
    server = Server(store.root)
    try:
        yield {"server": server, "keyframes": keyframes, "first_pass": first_pass}
    finally:
        server.stop()


def _rss(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError(f"no VmRSS for {pid}")


def _check_day(tokens: list[int], rss: dict[int, int], first_pass: int) -> None:
    assert len(tokens) == LENGTH
    seen_once, after = max(tokens[:first_pass]), max(tokens[first_pass:])
    assert after <= 1.02 * seen_once, (seen_once, after)
    print(
        f"token: largest {max(tokens[:100])} in the first 100 keyframes, {seen_once} in the "
        f"first pass ({first_pass}), {after} after it; RSS {rss}"
    )
    grown = rss[LENGTH] - rss[1000]
    assert grown < 5 * MB, f"RSS grew by {grown / MB:.1f} MB from keyframe 1,000 to {LENGTH:,}"


def test_ten_thousand_keyframes_over_rest(served: dict[str, Any]) -> None:
    server, keyframes = served["server"], served["keyframes"]
    tokens: list[int] = []
    rss: dict[int, int] = {}
    with httpx.Client(base_url=server.url, timeout=30) as http:
        for t, frame in enumerate(keyframes, start=1):
            body = {"keyframes": [frame], "start": t == 1}
            response = http.post("/v1/models/stream/sequences/day-rest", json=body)
            assert response.status_code == 200, (t, response.text)
            reply = response.json()
            assert reply["step"] == t
            tokens.append(len(reply["state"]))
            if t in (1000, LENGTH):
                rss[t] = _rss(server.proc.pid)
    _check_day(tokens, rss, served["first_pass"])


def test_ten_thousand_keyframes_over_the_websocket(served: dict[str, Any]) -> None:
    server, keyframes = served["server"], served["keyframes"]
    tokens: list[int] = []
    rss: dict[int, int] = {}
    url = server.url.replace("http://", "ws://")
    with connect(f"{url}/v1/models/stream/stream", max_size=None) as ws:
        for t, frame in enumerate(keyframes, start=1):
            ws.send(json.dumps(frame))
            reply = json.loads(ws.recv(timeout=30))
            assert reply.get("step") == t, reply
            tokens.append(len(reply["state"]))
            if t in (1000, LENGTH):
                rss[t] = _rss(server.proc.pid)
    _check_day(tokens, rss, served["first_pass"])
