"""Triton's sequence parameters, as the v2 protocols (REST and gRPC) carry them.

``sequence_id`` (a positive integer or a non-empty string; 0 or absent: no
sequence), ``sequence_start`` and ``sequence_end`` (booleans), read from an
infer request's ``parameters`` exactly as Triton's clients send them. The
inputs of such a request are the newest window's tensors; the server keeps
the rest of the state (Triton's implicit state).

Beyond Triton: every step's response carries ``parameters.sequence_state``,
the signed state token, and a ``sequence_start`` that carries it back as
``parameters.sequence_state`` resumes the sequence there, on any replica that
shares ``GNET_SEQUENCE_KEY`` — so a replica's death costs a v2 client one
retry too, not the sequence.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from service.failures import InvalidInput
from service.sequences.steps import check_sequence_id

STATE_PARAMETER = "sequence_state"


@dataclass(frozen=True)
class SequenceParameters:
    sequence_id: str
    start: bool
    end: bool
    state: str | None = None
    """A state token to resume from (with ``start``)."""


def _flag(parameters: Mapping[str, Any], name: str) -> bool:
    value = parameters.get(name, False)
    if type(value) is not bool:
        raise InvalidInput(f"{name} must be a boolean, got {value!r}", field=f"parameters.{name}")
    return value


def sequence_parameters(parameters: Mapping[str, Any] | None) -> SequenceParameters | None:
    """The request's sequence parameters; None when it names no sequence."""
    parameters = parameters or {}
    raw = parameters.get("sequence_id")
    start, end = _flag(parameters, "sequence_start"), _flag(parameters, "sequence_end")
    if raw is None or raw == 0 or raw == "":
        if start or end or STATE_PARAMETER in parameters:
            raise InvalidInput(
                f"sequence_start / sequence_end / {STATE_PARAMETER} need a sequence_id",
                field="parameters.sequence_id",
            )
        return None
    if type(raw) is int and raw > 0:
        sequence_id = str(raw)
    elif isinstance(raw, str):
        try:
            sequence_id = check_sequence_id(raw)
        except InvalidInput as error:
            raise InvalidInput(error.message, field="parameters.sequence_id") from error
    else:
        raise InvalidInput(
            f"sequence_id must be a positive integer or a string, got {raw!r}"[:200],
            field="parameters.sequence_id",
        )
    state = parameters.get(STATE_PARAMETER)
    if state is not None and not isinstance(state, str):
        raise InvalidInput(
            f"{STATE_PARAMETER} must be a state token (a string)",
            field=f"parameters.{STATE_PARAMETER}",
        )
    return SequenceParameters(sequence_id, start, end, state)
