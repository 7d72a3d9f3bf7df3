"""A sequence's state tensor as a state token carries it: whole, or what changed.

A chain model's state is ~190 kB of float32, almost all of it as the model's
initial state left it (the pairs of tracks never seen together). Signed with
that initial state as ``reference``, a token carries only the entries that
differ from it, bit for bit (their positions as little-endian uint32, then
their float32 values): tens of kB or less before compression, where packing the
whole tensor cost more than the model's own step (``benchmarks/results``,
issue 37). Opened, the changes are laid over the same model version's initial
state (a token is bound to its version). Without a reference the tensor goes
whole.

In the token's JSON head the tensor is ``null`` (none), ``{"size": n,
"changed": null}`` (whole: 4n bytes follow) or ``{"size": n, "changed": m}``
(8m bytes follow). Every malformed field is a :class:`ValueError`, which the
token module refuses as an invalid state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

F32 = np.dtype("<f4")
U32 = np.dtype("<u4")


@dataclass(frozen=True, eq=False)
class CarriedTensor:
    """The tensor a token carried: ``whole``, or ``size`` entries of which ``positions``
    hold ``values`` and the rest the model's initial state."""

    size: int
    whole: np.ndarray | None = None
    positions: np.ndarray | None = None
    values: np.ndarray | None = None

    def on(self, initial: np.ndarray | None) -> np.ndarray:
        """The tensor, laid over ``initial`` (the model's own initial state) if it carried
        changes; ValueError if they do not fit it."""
        if self.whole is not None:
            return self.whole
        assert self.positions is not None and self.values is not None
        if initial is None:
            raise ValueError("tensor: changes to a state this model does not keep")
        if initial.size != self.size or initial.dtype != np.float32:
            raise ValueError(
                f"tensor: changes to a state of {self.size} values; this model's has {initial.size}"
            )
        tensor = np.array(initial, dtype=np.float32, copy=True)
        tensor[self.positions] = self.values
        return tensor


def encode(tensor: np.ndarray, reference: np.ndarray | None) -> tuple[dict[str, Any], bytes]:
    """The JSON field and the bytes of ``tensor``: its changes from ``reference`` when that
    is a state of the same size, else the whole."""
    flat = np.ascontiguousarray(tensor, dtype=F32).reshape(-1)
    if reference is None or reference.size != flat.size or reference.dtype != np.float32:
        return {"size": int(flat.size), "changed": None}, flat.tobytes()
    base = np.ascontiguousarray(reference, dtype=F32).reshape(-1)
    changed = np.flatnonzero(flat.view(U32) != base.view(U32))  # bits: NaN, -0.0 kept
    tail = changed.astype(U32).tobytes() + flat[changed].tobytes()
    return {"size": int(flat.size), "changed": len(changed)}, tail


def decode(field: Any, tail: bytes) -> CarriedTensor | None:
    """What :func:`encode` wrote (``field`` its JSON, ``tail`` its bytes)."""
    if field is None:
        if tail:
            raise ValueError("tensor: bytes after a document that carries none")
        return None
    if not isinstance(field, dict) or set(field) != {"size", "changed"}:
        raise ValueError("tensor: not {size, changed}")
    size, changed = field["size"], field["changed"]
    if type(size) is not int or size < 0:
        raise ValueError(f"tensor: size {size!r}")
    if changed is None:
        if len(tail) != 4 * size:
            raise ValueError(f"tensor: {len(tail)} bytes are not {size} float32 values")
        return CarriedTensor(size, whole=np.frombuffer(tail, dtype=F32).astype(np.float32))
    if type(changed) is not int or not 0 <= changed <= size or len(tail) != 8 * changed:
        raise ValueError(f"tensor: {changed!r} changes in {len(tail)} bytes")
    positions = np.frombuffer(tail[: 4 * changed], dtype=U32).astype(np.int64)
    if changed and (positions[-1] >= size or np.any(np.diff(positions) <= 0)):
        raise ValueError("tensor: change positions out of order or past its size")
    values = np.frombuffer(tail[4 * changed :], dtype=F32).astype(np.float32)
    return CarriedTensor(size, positions=positions, values=values)
