"""What the registry holds of one model, and the rules for letting loaded versions go.

:class:`Served` is one model's snapshot of the store (versions, aliases,
manifests), its default :class:`~service.runtime.LoadedModel` and the other
versions loaded on demand (an LRU). :func:`keep` holds one more within
``GNET_MAX_LOADED_VERSIONS`` and :func:`make_room` lets versions go to fit
``GNET_MODEL_MEMORY_MB`` (:mod:`service.model_memory`); neither ever lets go a
default, nor a version a live sequence runs on (``pins``).
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field

from model_store import LATEST, PRODUCTION, Manifest
from service.failures import NotFound
from service.model_memory import ModelMemory
from service.runtime import LoadedModel

log = logging.getLogger("gnet.registry")
Pins = set[tuple[str, int]]


@dataclass
class Served:
    """What the service knows and holds of one model."""

    name: str
    versions: list[int] = field(default_factory=list)
    aliases: dict[str, int] = field(default_factory=dict)
    manifests: dict[int, Manifest] = field(default_factory=dict)
    default: LoadedModel | None = None
    others: OrderedDict[int, LoadedModel] = field(default_factory=OrderedDict)
    failed: dict[int, tuple[float, str]] = field(default_factory=dict)
    problem: str | None = None
    """Why it is served degraded (its aliases.json cannot be read), if it is."""
    aliases_from: str | None = None
    """Where ``aliases`` were last read: ``aliases.json``, the store's history, or nowhere yet."""

    @property
    def target(self) -> int | None:
        """The version the store says should answer by default."""
        return self.aliases.get(PRODUCTION) or (self.versions[-1] if self.versions else None)

    def refusal(self) -> str | None:
        """Why the version that should answer by default was refused (None: it was not)."""
        target = self.target
        if target is None or target not in self.failed:
            return None
        return f"refused {self.name}:{target} ({self.failed[target][1]})"

    def alias_version(self, alias: str) -> int:
        """The version ``alias`` names in the snapshot (404 ``alias_not_found`` if none)."""
        if alias == LATEST and self.versions:
            return self.versions[-1]
        if alias in self.aliases:
            return self.aliases[alias]
        raise NotFound(
            f"model {self.name!r} has no alias {alias!r}",
            code="alias_not_found",
            field="alias",
            allowed=[*sorted(self.aliases), LATEST],
        )

    def loaded(self) -> list[int]:
        held = list(self.others)
        return sorted(held + ([self.default.version] if self.default else []))


def keep(served: Served, model: LoadedModel, max_versions: int, pins: Pins) -> None:
    """Hold ``model`` among the others, within ``max_versions`` — letting go the least
    recently used first, never one a live sequence runs on."""
    served.others[model.version] = model
    served.others.move_to_end(model.version)
    while len(served.others) > max_versions:
        victim = next(
            (v for v in served.others if (served.name, v) not in pins and v != model.version),
            None,
        )
        if victim is None:
            break  # the rest run live sequences: the memory budget bounds them
        del served.others[victim]


def held_versions(models: Mapping[str, Served]) -> Pins:
    """Every (model, version) loaded: defaults and others."""
    held: Pins = set()
    for name, served in list(models.items()):
        held |= {(name, v) for v in served.loaded()}
    return held


def make_room(
    models: Mapping[str, Served], served: Served, version: int, memory: ModelMemory, pins: Pins
) -> None:
    """Let unpinned other versions go until ``version`` fits GNET_MODEL_MEMORY_MB;
    :class:`~service.failures.QuotaExceeded` (429) if it cannot."""
    key = (served.name, version)
    needed = memory.estimate(key, served.manifests.get(version))
    while (held := memory.held(held_versions(models))) + needed > memory.budget:
        victims = [
            (s, v) for s in [served, *models.values()] for v in s.others if (s.name, v) not in pins
        ]
        if not victims:
            raise memory.refusal(served.name, version, needed, held)
        owner, victim = victims[0]
        del owner.others[victim]
        log.info("letting %s:%s go for %s:%s", owner.name, victim, served.name, version)
