"""A decoded state token's state, checked against its model as input is.

A token only a key holder can mint still carries what that holder wrote: a
state tensor of the wrong size, none where the model keeps one, NaN, more
kept keyframes than a window needs, a step count below what it kept. Each is
an :class:`~service.failures.InvalidStateToken` naming ``state`` and what is
wrong (422 on every transport), before the state reaches a predictor.
"""

from __future__ import annotations

import numpy as np

from service.failures import InvalidStateToken
from service.predictors import SequenceState

MAX_STEPS = 2**31 - 1


def _refused(message: str) -> InvalidStateToken:
    return InvalidStateToken(f"state token's state is invalid: {message}", field="state")


def check_state(state: SequenceState, initial: SequenceState, max_kept: int) -> None:
    """``state`` is shaped like ``initial`` (the model's own starting state), finite, and
    keeps at most ``max_kept`` keyframes, no more than the steps it counts."""
    if not 0 <= state.steps <= MAX_STEPS:
        raise _refused(f"steps = {state.steps} is not a step count")
    if len(state.keyframes) > max_kept:
        raise _refused(
            f"it keeps {len(state.keyframes)} keyframes; this model keeps at most {max_kept}"
        )
    if len(state.keyframes) > state.steps:
        raise _refused(f"it keeps {len(state.keyframes)} keyframes after {state.steps} steps")
    want = initial.tensor
    got = state.tensor
    if want is None:
        if got is not None:
            raise _refused("it carries a state tensor; this model keeps none")
        return
    if got is None:
        raise _refused(f"it carries no state tensor; this model keeps one of shape {want.shape}")
    if got.shape != want.shape or got.dtype != want.dtype:
        raise _refused(
            f"its state tensor is {got.dtype}{list(got.shape)}; this model's is "
            f"{want.dtype}{list(want.shape)}"
        )
    if not np.all(np.isfinite(got)):
        raise _refused("its state tensor holds NaN or infinity")
