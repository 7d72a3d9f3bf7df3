"""The alias questions every backend answers alike, from its own listing and history.

``alias_at`` (which version an alias named at a time) and ``version_of``
(which version an alias names now, ``latest`` included) need nothing but a
backend's ``versions``, ``aliases`` and ``history``; the folder store and the
S3 store both take them from here, and ``rollback_target`` (where a rollback
goes) too, each under its own kind of write guard.
"""

from __future__ import annotations

from datetime import datetime

from model_store._exceptions import AliasError, AliasNotFoundError, VersionNotFoundError
from model_store._history import AliasChange, alias_at
from model_store._names import LATEST, validate_alias, validate_name


def rollback_target(name: str, alias: str, history: list[AliasChange]) -> int:
    """Where ``alias`` pointed before its last change, from the model's whole history.

    Rolling back twice returns to where it started: each rollback is a change.
    """
    mine = [e for e in history if e.alias == alias]
    if not mine:
        raise AliasNotFoundError(
            f"model {name}: alias {alias!r} was never set", name=name, alias=alias
        )
    target = mine[-1].from_
    if target is None:
        raise AliasError(
            f"model {name}: alias {alias!r} has no earlier version to roll back to "
            f"(its last change set it to {mine[-1].to} from nothing)",
            name=name,
            alias=alias,
        )
    return target


class AliasQueries:
    """``alias_at`` and ``version_of`` over the three reads a backend provides."""

    def versions(self, name: str) -> list[int]:
        raise NotImplementedError

    def aliases(self, name: str) -> dict[str, int]:
        raise NotImplementedError

    def history(self, name: str, alias: str | None = None) -> list[AliasChange]:
        raise NotImplementedError

    def alias_at(self, name: str, alias: str, when: datetime) -> int | None:
        """The version ``alias`` pointed at at time ``when`` (None: it was not set then)."""
        if when.tzinfo is None:
            raise ValueError(f"naive datetime {when.isoformat()}: give a timezone (e.g. UTC)")
        validate_name(name)
        if validate_alias(alias) == LATEST:
            raise AliasError(f"{name}: 'latest' is computed, it has no history", name=name)
        return alias_at(self.history(name, alias), alias, when)

    def version_of(self, name: str, alias: str) -> int:
        """The version an alias points at now; ``latest`` is the highest version."""
        validate_name(name)
        validate_alias(alias)
        if alias == LATEST:
            versions = self.versions(name)
            if not versions:
                raise VersionNotFoundError(f"model {name} has no versions", name=name)
            return versions[-1]
        aliases = self.aliases(name)
        if alias not in aliases:
            raise AliasNotFoundError(
                f"model {name} has no alias {alias!r}; aliases: {sorted(aliases)} (and 'latest')",
                name=name,
                alias=alias,
            )
        return aliases[alias]
