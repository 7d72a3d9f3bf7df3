"""State tokens: a live sequence's state, encrypted and bound, so it can move to another replica.

Every step's answer carries ``state``:
``"g3." base64url(key id [4] | nonce [12] | AES-256-GCM ciphertext and tag)``.
The plaintext is zlib-compressed (level 1): a 4-byte little-endian length, that
many bytes of compact JSON ``{"iat", "model", "version", "family", "caller",
"sequence_id", "steps", "keyframes", "tensor"}``, then the stateful family's state
tensor as :mod:`service.sequences.token_tensors` writes it: the entries that differ
from the model's initial state, as they lie in memory (a chain model's ~190 kB
state is almost all as it started), not the whole tensor as base64 inside JSON.
``g2.`` tokens (the state as base64 inside the JSON, before) are still opened, so
a sequence moves across a rolling upgrade; none is issued. AEAD, not a MAC: a
token does not show the keyframes it carries, and nobody without the key can
mint or alter one.

* Keys (``GNET_SEQUENCE_KEY``): a list; the first encrypts, every one decrypts,
  so a key is rotated by putting the new one first and dropping the old one
  once ``GNET_SEQUENCE_TOKEN_TTL_S`` has passed. Each secret (≥ 32 bytes,
  refused at start-up otherwise) is stretched by HKDF-SHA256 into the AES key;
  the key id (4 bytes of a hash of that key) picks the key without trying all.
* Binding: a token resumes only the model, the sequence id and the caller it
  was issued to, and only within its maximum age (``iat`` + TTL).
* Size: the server never issues a token larger than it accepts back
  (``GNET_MAX_STATE_TOKEN_BYTES``): the step that would grow it is refused
  with :class:`~service.failures.LimitExceeded`, and the sequence stays as it
  was. The inflated document is capped as well, so a token never inflates
  into more than a live sequence may hold.

Every refusal on the way in is an :class:`~service.failures.InvalidStateToken`
naming the field ``state`` and what is wrong — never anything else, whatever
the bytes.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import math
import secrets
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.ciphers.aead import AESGCM
from cryptography.hazmat.primitives.kdf.hkdf import HKDF
from pydantic import ValidationError

from scene_graph import Keyframe
from service.failures import LimitExceeded
from service.predictors import SequenceState
from service.sequences.token_plaintext import json_document, pack, refused, unb64, unpack
from service.sequences.token_tensors import CarriedTensor, decode, encode

PREFIX = "g3."
JSON_PREFIX = "g2."  # the state inside the JSON as base64: opened, no longer issued
COMPRESSION = 1  # zlib's fastest level: a state is mostly zeros
NONCE = 12
KEY_ID = 4
CLOCK_SKEW_S = 60.0  # replicas' clocks may differ this much


def new_key() -> bytes:
    """The per-process secret used when ``GNET_SEQUENCE_KEY`` is unset."""
    return secrets.token_bytes(32)


def _b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode("ascii")


def _aes_key(secret: bytes) -> bytes:
    kdf = HKDF(algorithm=hashes.SHA256(), length=32, salt=None, info=b"gnet state token v2")
    return kdf.derive(secret)


@dataclass(frozen=True)
class TokenContent:
    """What a verified token says."""

    model: str
    version: int
    family: str
    sequence_id: str
    caller: str
    issued_at: float
    state: SequenceState
    """The state; its tensor None where the token carried changes (:meth:`state_on`)."""
    carried: CarriedTensor | None = None

    def state_on(self, initial: SequenceState) -> SequenceState:
        """The state, its tensor's changes laid over ``initial`` (the model version's own
        initial state); :class:`InvalidStateToken` if they do not fit it."""
        if self.carried is None or self.carried.whole is not None:
            return self.state
        try:
            tensor = self.carried.on(initial.tensor)
        except ValueError as error:
            raise refused(f"state token content is malformed: {error}"[:300]) from error
        return SequenceState(keyframes=self.state.keyframes, tensor=tensor, steps=self.state.steps)


class StateTokens:
    """Issues and opens state tokens under a list of keys (the first issues)."""

    def __init__(
        self,
        keys: Sequence[bytes],
        *,
        ttl_s: float = 3600.0,
        max_token_bytes: int = 256 << 10,
        max_document_bytes: int = 1 << 20,
        clock: Callable[[], float] = time.time,
    ) -> None:
        if not keys:
            raise ValueError("at least one key")
        self._ciphers: dict[bytes, AESGCM] = {}
        for secret in keys:
            aes = _aes_key(secret)
            self._ciphers.setdefault(hashlib.sha256(aes).digest()[:KEY_ID], AESGCM(aes))
        self._signing = next(iter(self._ciphers))
        self.ttl_s = ttl_s
        self.max_token_bytes = max_token_bytes
        self.max_document_bytes = max_document_bytes
        self.clock = clock

    # -- issuing -------------------------------------------------------------------

    def sign(
        self,
        model: str,
        version: int,
        family: str,
        state: SequenceState,
        *,
        sequence_id: str,
        caller: str,
        reference: np.ndarray | None = None,
    ) -> str:
        """The token of ``state``; :class:`LimitExceeded` if it would be too large to take
        back. ``reference``: the model's initial state tensor, which the token then
        carries only the changes from."""
        field, tail = None, b""
        if state.tensor is not None:
            field, tail = encode(state.tensor, reference)
        document = {
            "iat": round(self.clock(), 3),
            "model": model,
            "version": version,
            "family": family,
            "caller": caller,
            "sequence_id": sequence_id,
            "steps": state.steps,
            "keyframes": [k.model_dump(mode="json", exclude_none=True) for k in state.keyframes],
            "tensor": field,
        }
        plain = pack(document, tail)
        if len(plain) > self.max_document_bytes:
            raise self._too_large(f"a {len(plain)}-byte state document")
        nonce = secrets.token_bytes(NONCE)
        packed = zlib.compress(plain, COMPRESSION)
        sealed = self._ciphers[self._signing].encrypt(nonce, packed, None)
        token = PREFIX + _b64(self._signing + nonce + sealed)
        if len(token) > self.max_token_bytes:
            raise self._too_large(f"a {len(token)}-byte state token")
        return token

    def _too_large(self, what: str) -> LimitExceeded:
        return LimitExceeded(
            f"after this step the sequence's state would be {what}, over the limit "
            f"GNET_MAX_STATE_TOKEN_BYTES = {self.max_token_bytes} the server accepts back: "
            "send smaller keyframes (fewer nodes or edges); the sequence is unchanged",
            field="keyframes",
        )

    # -- opening -------------------------------------------------------------------

    def verify(
        self, token: str, model: str, *, sequence_id: str | None, caller: str
    ) -> TokenContent:
        """The token's content, if it is ours, unexpired, and ``model``'s, ``caller``'s and
        ``sequence_id``'s (None: any of the caller's sequences, which the WebSocket adopts)."""
        if len(token) > self.max_token_bytes:
            raise refused(
                f"state token of {len(token)} characters is longer than the limit "
                f"GNET_MAX_STATE_TOKEN_BYTES = {self.max_token_bytes}"
            )
        document, tail = self._open(token)
        try:
            content = self._content(document, tail)
        except (KeyError, TypeError, ValueError) as error:  # only a key holder could get here
            raise refused(f"state token content is malformed: {error}"[:300]) from error
        if content.model != model:
            raise refused(f"state token was made by model {content.model!r}, not {model!r}")
        if content.caller != caller:
            raise refused("state token was issued to another caller")
        if sequence_id is not None and content.sequence_id != sequence_id:
            raise refused(
                f"state token belongs to sequence {content.sequence_id!r}, not {sequence_id!r}"
            )
        age = self.clock() - content.issued_at
        if age > self.ttl_s:
            raise refused(
                f"state token expired: issued {age:.0f} s ago, past the limit "
                f"GNET_SEQUENCE_TOKEN_TTL_S = {self.ttl_s:g}"
            )
        if age < -CLOCK_SKEW_S:
            raise refused("state token was issued in the future")
        return content

    def _open(self, token: str) -> tuple[dict[str, Any], bytes]:
        if not token.startswith((PREFIX, JSON_PREFIX)):
            raise refused("state is not a state token (g3.base64url)")
        try:
            raw = unb64(token[len(PREFIX) :])
        except (binascii.Error, ValueError) as error:
            raise refused("state token does not verify: not base64url (truncated?)") from error
        if len(raw) < KEY_ID + NONCE + 16:
            raise refused("state token does not verify: truncated")
        cipher = self._ciphers.get(raw[:KEY_ID])
        if cipher is None:
            raise refused(
                "state token was issued under a key this server does not hold "
                "(GNET_SEQUENCE_KEY differs, or the key was rotated out)"
            )
        nonce, sealed = raw[KEY_ID : KEY_ID + NONCE], raw[KEY_ID + NONCE :]
        try:
            packed = cipher.decrypt(nonce, sealed, None)
        except InvalidTag as error:
            raise refused("state token does not verify: forged, truncated, or altered") from error
        inflater = zlib.decompressobj()
        try:
            plain = inflater.decompress(packed, self.max_document_bytes)
        except zlib.error as error:
            raise refused(f"state token does not inflate: {error}") from error
        if not inflater.eof:
            raise refused(
                f"state token inflates past {self.max_document_bytes} bytes "
                "(GNET_MAX_SEQUENCE_BYTES)"
            )
        if token.startswith(JSON_PREFIX):
            return json_document(plain)
        return unpack(plain)

    @staticmethod
    def _content(document: dict[str, Any], tail: bytes) -> TokenContent:
        try:
            keyframes = tuple(Keyframe.model_validate(k) for k in document["keyframes"])
        except ValidationError as error:
            raise ValueError(f"keyframes: {error.errors()[0]['msg']}") from error
        carried = decode(document["tensor"], tail)
        tensor = None if carried is None else carried.whole
        steps, version, issued = document["steps"], document["version"], document["iat"]
        if type(steps) is not int or type(version) is not int or version < 1:
            raise ValueError("steps and version must be whole numbers")
        if type(issued) not in (int, float) or not math.isfinite(issued):
            raise ValueError(f"iat {issued!r} is not a time")
        state = SequenceState(keyframes=keyframes, tensor=tensor, steps=steps)
        return TokenContent(
            model=str(document["model"]),
            version=version,
            family=str(document["family"]),
            sequence_id=str(document["sequence_id"]),
            caller=str(document["caller"]),
            issued_at=float(issued),
            state=state,
            carried=carried,
        )
