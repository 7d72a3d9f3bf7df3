"""A state token's plaintext: a JSON head behind its 4-byte little-endian length, then
the state tensor's bytes (:mod:`service.sequences.token_tensors`); and the ``g2.``
plaintext before it, all JSON, the tensor as base64 inside."""

from __future__ import annotations

import base64
import binascii
import json
import struct
from typing import Any

from service.failures import InvalidStateToken

LENGTH = struct.Struct("<I")


def refused(message: str) -> InvalidStateToken:
    """The one refusal of a token: an invalid state, naming ``state``."""
    return InvalidStateToken(message, field="state")


def unb64(text: str) -> bytes:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))


def pack(document: dict[str, Any], tail: bytes) -> bytes:
    """A token's plaintext: the document's JSON behind its length, then the tensor's bytes."""
    head = json.dumps(document, separators=(",", ":")).encode()
    return b"".join((LENGTH.pack(len(head)), head, tail))


def unpack(plain: bytes) -> tuple[dict[str, Any], bytes]:
    """The document of a plaintext :func:`pack` made, and the bytes after it;
    :class:`InvalidStateToken` for anything else."""
    if len(plain) < LENGTH.size:
        raise refused("state token content is truncated")
    (length,) = LENGTH.unpack_from(plain)
    end = LENGTH.size + length
    if end > len(plain):
        raise refused("state token content is truncated")
    return _json_object(plain[LENGTH.size : end]), plain[end:]


def json_document(plain: bytes) -> tuple[dict[str, Any], bytes]:
    """A ``g2.`` token's document, its base64 state as the whole tensor's bytes."""
    document = _json_object(plain)
    tensor = document.get("tensor")
    if tensor is None:
        return document, b""
    try:
        raw = unb64(str(tensor))
    except (binascii.Error, ValueError) as error:
        raise refused("state token content is malformed: tensor is not base64") from error
    return {**document, "tensor": {"size": len(raw) // 4, "changed": None}}, raw


def _json_object(text: bytes) -> dict[str, Any]:
    try:
        document = json.loads(text)
    except (ValueError, RecursionError) as error:
        raise refused("state token content is not JSON") from error
    if not isinstance(document, dict):
        raise refused("state token content is not an object")
    return document
