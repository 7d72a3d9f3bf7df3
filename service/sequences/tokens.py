"""State tokens: a live sequence's state, signed, so that it can move to another replica.

Every step's answer carries ``state``: ``base64url(payload) "." base64url(mac)``,
where the payload is zlib-compressed compact JSON ``{"model", "version", "family", "steps",
"keyframes", "tensor"}`` (``tensor`` the stateful family's state as base64 of
little-endian float32, or null) and the MAC is HMAC-SHA256 of the payload
bytes under ``GNET_SEQUENCE_KEY``. A replica that shares the key resumes the
sequence exactly where the token was cut; without the key (a random one per
process when it is unset) nobody can mint a token, so a client can never feed
the model a state it did not produce. Keyframes are re-validated by the
contract's schema on the way in, even under a good MAC.

Every refusal is an :class:`~service.failures.InvalidStateToken` naming the
field ``state`` and what is wrong with it: not a token, a bad signature
(forged, truncated, or signed under another key), or made by another model.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import json
import secrets
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ValidationError

from scene_graph import Keyframe
from service.failures import InvalidStateToken
from service.predictors import SequenceState

MAX_TOKEN_CHARS = 1 << 20


def new_key() -> bytes:
    """The per-process key used when ``GNET_SEQUENCE_KEY`` is unset."""
    return secrets.token_bytes(32)


def _b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode("ascii")


def _unb64(text: str) -> bytes:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))


@dataclass(frozen=True)
class TokenContent:
    """What a verified token says."""

    model: str
    version: int
    family: str
    state: SequenceState


class StateTokens:
    """Signs and verifies state tokens under one key."""

    def __init__(self, key: bytes) -> None:
        self._key = key

    def _mac(self, payload: bytes) -> bytes:
        return hmac.new(self._key, payload, hashlib.sha256).digest()

    def sign(self, model: str, version: int, family: str, state: SequenceState) -> str:
        tensor = None
        if state.tensor is not None:
            tensor = _b64(np.ascontiguousarray(state.tensor, dtype="<f4").tobytes())
        document = {
            "model": model,
            "version": version,
            "family": family,
            "steps": state.steps,
            "keyframes": [k.model_dump(mode="json") for k in state.keyframes],
            "tensor": tensor,
        }
        payload = zlib.compress(json.dumps(document, separators=(",", ":")).encode(), 6)
        return f"{_b64(payload)}.{_b64(self._mac(payload))}"

    def verify(self, token: str, model: str) -> TokenContent:
        """The token's content; :class:`InvalidStateToken` unless it is ours and ``model``'s."""
        if len(token) > MAX_TOKEN_CHARS:
            raise InvalidStateToken(f"state token longer than {MAX_TOKEN_CHARS}", field="state")
        head, dot, tail = token.partition(".")
        try:
            payload, mac = _unb64(head), _unb64(tail)
        except (binascii.Error, ValueError):
            dot = ""
        if not dot or not head or not tail:
            raise InvalidStateToken(
                "state is not a state token (base64url.base64url)", field="state"
            )
        if not hmac.compare_digest(mac, self._mac(payload)):
            raise InvalidStateToken(
                "state token signature does not verify: forged, truncated, or signed "
                "under another GNET_SEQUENCE_KEY",
                field="state",
            )
        inflater = zlib.decompressobj()
        document: dict[str, Any] = json.loads(inflater.decompress(payload, MAX_TOKEN_CHARS))
        if document["model"] != model:
            raise InvalidStateToken(
                f"state token was made by model {document['model']!r}, not {model!r}",
                field="state",
            )
        try:
            keyframes = tuple(Keyframe.model_validate(k) for k in document["keyframes"])
        except ValidationError as error:  # only a key holder could get here
            raise InvalidStateToken(f"state token keyframes: {error}", field="state") from error
        tensor = None
        if document["tensor"] is not None:
            tensor = np.frombuffer(_unb64(document["tensor"]), dtype="<f4").astype(np.float32)
        state = SequenceState(keyframes=keyframes, tensor=tensor, steps=int(document["steps"]))
        return TokenContent(model, int(document["version"]), str(document["family"]), state)
