"""State tokens alone: encrypted, bound to model, sequence and caller, aged, rotated, sized,
and every bad token a refusal naming ``state`` — never another exception."""

from __future__ import annotations

import base64
import os
import random
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest

from scene_graph import Keyframe
from service.failures import InvalidStateToken, LimitExceeded
from service.predictors import SequenceState
from service.sequences.tokens import StateTokens
from service.settings import Settings
from tests.service_fixtures import REPO, gnet

OLD = b"old-key-of-this-test-0123456789abcdef"
NEW = b"new-key-of-this-test-0123456789abcdef"


class Clock:
    def __init__(self) -> None:
        self.now = 1_800_000_000.0

    def __call__(self) -> float:
        return self.now


def _state(edges: int = 3) -> SequenceState:
    keyframe = Keyframe.model_validate(
        {
            "nodes": [{"id": 1, "label": "Hand"}, {"id": 2, "label": "Knife"}],
            "edges": [{"source": 1, "target": 2, "relation": "touching"}] * edges,
        }
    )
    return SequenceState(keyframes=(keyframe,), tensor=np.arange(4, dtype=np.float32), steps=7)


def _sign(tokens: StateTokens, **bound: str) -> str:
    where = {"sequence_id": "s-1", "caller": "key:robot"} | bound
    return tokens.sign(
        "maniac", 3, "gnet", _state(), sequence_id=where["sequence_id"], caller=where["caller"]
    )


def test_a_token_round_trips_and_hides_its_keyframes() -> None:
    tokens = StateTokens([NEW])
    token = _sign(tokens)
    raw = base64.urlsafe_b64decode(token[3:] + "=" * (-len(token[3:]) % 4))
    assert b"Knife" not in raw and b"touching" not in raw
    with pytest.raises(zlib.error):  # encrypted: not even the compressed plaintext shows
        zlib.decompress(raw[16:])
    content = tokens.verify(token, "maniac", sequence_id="s-1", caller="key:robot")
    assert (content.version, content.family, content.state.steps) == (3, "gnet", 7)
    assert content.state.keyframes == _state().keyframes
    np.testing.assert_array_equal(content.state.tensor, np.arange(4, dtype=np.float32))


def test_a_token_is_bound_to_model_sequence_and_caller() -> None:
    tokens = StateTokens([NEW])
    token = _sign(tokens)
    cases = [
        ("msrc9", "s-1", "key:robot", "made by model 'maniac', not 'msrc9'"),
        ("maniac", "s-2", "key:robot", "belongs to sequence 's-1', not 's-2'"),
        ("maniac", "s-1", "key:other", "issued to another caller"),
    ]
    for model, sequence_id, caller, message in cases:
        with pytest.raises(InvalidStateToken, match=message) as caught:
            tokens.verify(token, model, sequence_id=sequence_id, caller=caller)
        assert caught.value.field == "state"
    # The WebSocket adopts the token's own sequence id: any id, but still the caller's.
    assert tokens.verify(token, "maniac", sequence_id=None, caller="key:robot").sequence_id == "s-1"


def test_a_token_expires_after_its_ttl() -> None:
    clock = Clock()
    tokens = StateTokens([NEW], ttl_s=600, clock=clock)
    token = _sign(tokens)
    clock.now += 599
    tokens.verify(token, "maniac", sequence_id="s-1", caller="key:robot")
    clock.now += 2
    with pytest.raises(InvalidStateToken, match=r"expired.*GNET_SEQUENCE_TOKEN_TTL_S = 600"):
        tokens.verify(token, "maniac", sequence_id="s-1", caller="key:robot")
    clock.now -= 3600  # issued an hour in the future as this clock sees it
    with pytest.raises(InvalidStateToken, match="future"):
        tokens.verify(token, "maniac", sequence_id="s-1", caller="key:robot")


def test_rotation_the_first_key_signs_every_key_verifies() -> None:
    before = StateTokens([OLD])
    during = StateTokens([NEW, OLD])
    after = StateTokens([NEW])
    old_token, new_token = _sign(before), _sign(during)
    for tokens, token in ((during, old_token), (during, new_token), (after, new_token)):
        tokens.verify(token, "maniac", sequence_id="s-1", caller="key:robot")
    with pytest.raises(InvalidStateToken, match="key this server does not hold"):
        after.verify(old_token, "maniac", sequence_id="s-1", caller="key:robot")
    with pytest.raises(InvalidStateToken, match="key this server does not hold"):
        before.verify(new_token, "maniac", sequence_id="s-1", caller="key:robot")


def test_a_token_is_never_larger_than_what_is_accepted_back() -> None:
    tokens = StateTokens([NEW], max_token_bytes=2048, max_document_bytes=1 << 20)
    big = SequenceState(
        keyframes=tuple(
            Keyframe.model_validate(
                {
                    "nodes": [{"id": i, "label": f"L{i}"} for i in range(40)],
                    "edges": [
                        {"source": i, "target": j, "relation": f"r{(i * j) % 97}"}
                        for i in range(40)
                        for j in range(i)
                    ],
                }
            )
            for _ in range(2)
        ),
        steps=2,
    )
    with pytest.raises(LimitExceeded, match="GNET_MAX_STATE_TOKEN_BYTES = 2048") as caught:
        tokens.sign("maniac", 1, "gnet", big, sequence_id="s", caller="c")
    assert caught.value.code == "limit_exceeded"
    small = _sign(tokens)
    assert len(small) <= 2048
    with pytest.raises(InvalidStateToken, match="longer than the limit"):
        tokens.verify(small + "A" * 2048, "maniac", sequence_id="s-1", caller="key:robot")


def test_every_mangled_token_is_a_state_refusal() -> None:
    """Truncations, flipped characters, random text, other formats: InvalidStateToken, each."""
    tokens = StateTokens([NEW])
    token = _sign(tokens)
    rng = random.Random(18)
    mangled = ["", "g2.", "x.y", "g2.!!!", "g2." + "A" * 40, token[:-1], token[:-4], token + "A"]
    for _ in range(300):
        chars = list(token)
        chars[rng.randrange(3, len(chars))] = rng.choice("ABCdef012-_")
        mangled.append("".join(chars))
        mangled.append(token[: rng.randrange(len(token))])
    for bad in mangled:
        if _decoded(bad) == _decoded(token):  # a last character's unused bits: same bytes
            continue
        with pytest.raises(InvalidStateToken) as caught:
            tokens.verify(bad, "maniac", sequence_id="s-1", caller="key:robot")
        assert caught.value.field == "state"


def _decoded(token: str) -> bytes | None:
    try:
        return base64.urlsafe_b64decode(token[3:] + "=" * (-len(token[3:]) % 4))
    except ValueError:
        return None


def test_short_keys_are_refused_at_start_up(monkeypatch: pytest.MonkeyPatch) -> None:
    assert len(Settings(sequence_key="a" * 32 + "," + "b" * 40).sequence_key) == 2
    with pytest.raises(ValueError, match="key 2 is 5 bytes"):
        Settings(sequence_key="a" * 32 + ",short")
    env = {k: v for k, v in os.environ.items() if not k.startswith("GNET_")}
    env["GNET_SEQUENCE_KEY"] = "too-short"
    refused = subprocess.run(
        gnet("serve"), cwd=REPO, capture_output=True, text=True, timeout=60, env=env
    )
    assert refused.returncode == 2 and "at least 32" in refused.stderr, refused.stderr


def test_a_service_without_a_key_warns(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    from service.assembly import Service

    with caplog.at_level("WARNING", logger="gnet.service"):
        Service(Settings(store=tmp_path))
    assert any("GNET_SEQUENCE_KEY is not set" in r.getMessage() for r in caplog.records)
    caplog.clear()
    with caplog.at_level("WARNING", logger="gnet.service"):
        Service(Settings(store=tmp_path, sequence_key="k" * 32))
    assert not any("GNET_SEQUENCE_KEY" in r.getMessage() for r in caplog.records)


def test_a_chain_sized_state_goes_as_bytes_and_round_trips_exactly() -> None:
    """A state of ~190 kB that is mostly zeros (a chain model's: the pairs never seen) is
    issued as ``g3.`` with its bytes as they lie, not as base64 inside the JSON, and comes
    back bit for bit, NaN payloads and negative zeros included."""
    tokens = StateTokens([NEW])
    tensor = np.zeros(47_776, dtype=np.float32)
    tensor[::97] = -1.0
    tensor[5:40] = np.arange(35, dtype=np.float32) / 7
    tensor[41] = -0.0
    state = SequenceState(tensor=tensor, steps=3)
    token = tokens.sign("maniac", 1, "chain", state, sequence_id="s", caller="c")
    assert token.startswith("g3.")
    assert len(token) < 16_000  # base64 inside JSON, at zlib's level 6, was 24 kB
    back = tokens.verify(token, "maniac", sequence_id="s", caller="c").state.tensor
    assert back is not None and back.tobytes() == tensor.tobytes()


def test_a_token_of_the_json_format_before_still_opens() -> None:
    """``g2.``: the state as base64 inside the JSON, as issued before; a replica not yet
    upgraded hands its sequences on."""
    import json
    import secrets

    tokens = StateTokens([NEW])
    key_id = next(iter(tokens._ciphers))
    document = {
        "iat": Clock()(),
        "model": "maniac",
        "version": 3,
        "family": "gnet",
        "caller": "key:robot",
        "sequence_id": "s-1",
        "steps": 7,
        "keyframes": [],
        "tensor": base64.urlsafe_b64encode(np.arange(4, dtype="<f4").tobytes()).decode(),
    }
    nonce = secrets.token_bytes(12)
    plain = zlib.compress(json.dumps(document).encode())
    old = (
        "g2."
        + base64.urlsafe_b64encode(
            key_id + nonce + tokens._ciphers[key_id].encrypt(nonce, plain, None)
        )
        .rstrip(b"=")
        .decode()
    )
    tokens.clock = Clock()
    content = tokens.verify(old, "maniac", sequence_id="s-1", caller="key:robot")
    assert content.state.steps == 7 and content.version == 3
    assert content.state.tensor is not None
    assert content.state.tensor.tolist() == [0.0, 1.0, 2.0, 3.0]


def test_a_token_signed_against_the_initial_state_carries_its_changes() -> None:
    """With the model's initial state as reference, a token carries only the entries that
    differ from it (before: the whole tensor), and is laid back over it bit for bit; laid
    over a state of another size, or with no tensor, it is a state refusal."""
    tokens = StateTokens([NEW])
    initial = np.random.default_rng(3).normal(size=47_776).astype(np.float32)  # incompressible
    tensor = initial.copy()
    tensor[[7, 900, 47_000]] = np.array([3.5, -0.0, 1e-30], dtype=np.float32)
    state = SequenceState(tensor=tensor, steps=4)
    token = tokens.sign("maniac", 1, "chain", state, sequence_id="s", caller="c", reference=initial)
    whole = tokens.sign("maniac", 1, "chain", state, sequence_id="s", caller="c")
    assert len(token) < 400 and len(whole) > 200_000
    content = tokens.verify(token, "maniac", sequence_id="s", caller="c")
    assert content.state.tensor is None  # changes: nothing to read until laid over
    back = content.state_on(SequenceState(tensor=initial)).tensor
    assert back is not None and back.tobytes() == tensor.tobytes()
    for other in (SequenceState(tensor=initial[:-1]), SequenceState()):
        with pytest.raises(InvalidStateToken, match="malformed: tensor") as caught:
            content.state_on(other)
        assert caught.value.field == "state"
