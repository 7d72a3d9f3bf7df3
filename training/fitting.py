"""What the two network loops (:mod:`training.train`, :mod:`training.train_temporal`) share:
the optimiser and its schedule, and the best-epoch rule. Seeding is
:func:`training.train.seed_everything` for both. Nothing here draws a random number, so
each loop's random-number order is its own, as it was before this module.
"""

from __future__ import annotations

import copy
from typing import Any

import torch


def optimiser(
    model: torch.nn.Module, lr: float, weight_decay: float, steps: int | None
) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LRScheduler | None]:
    """Adam, and a cosine decay over ``steps`` optimiser steps (None: a constant rate)."""
    adam = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
    if steps is None:
        return adam, None
    return adam, torch.optim.lr_scheduler.CosineAnnealingLR(adam, T_max=steps)


class BestEpoch:
    """The best validation epoch so far and its weights.

    An epoch is kept when its key (a tuple compared in order, e.g. (score, -loss): on a
    small validation split scores tie often, the second element breaks the tie) is
    strictly above the best one's; the first epoch to reach a key keeps it.
    """

    def __init__(self, start: tuple[float, float], model: torch.nn.Module) -> None:
        self.key = start
        self.epoch = -1
        self.state: dict[str, Any] = copy.deepcopy(model.state_dict())

    def offer(self, key: tuple[float, float], epoch: int, scored: torch.nn.Module) -> bool:
        """Keep ``scored``'s weights if ``key`` beats the best; whether it did."""
        if key > self.key:
            self.key, self.epoch = key, epoch
            self.state = copy.deepcopy(scored.state_dict())
            return True
        return False

    def restore(self, model: torch.nn.Module) -> None:
        """Load the best epoch's weights into ``model`` and put it in eval mode."""
        model.load_state_dict(self.state)
        model.eval()
