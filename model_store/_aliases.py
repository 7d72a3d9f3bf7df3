"""Alias operations: set, promote, remove, roll back, and ask about the past.

Every change runs under the model's lock, takes the current state from the
history (the source of truth, see ``_history``), appends the change, then
rewrites ``aliases.json``. Setting an alias to where it already points is
not a change and is not logged.
"""

from __future__ import annotations

import getpass
import os
import socket

from model_store._alias_queries import AliasQueries, rollback_target
from model_store._base import StoreBase
from model_store._exceptions import AliasError, AliasNotFoundError
from model_store._fs import locked
from model_store._history import (
    ALIASES,
    HISTORY,
    AliasChange,
    append_history,
    read_aliases,
    read_history,
    replay,
    write_aliases,
)
from model_store._manifest import utc_now
from model_store._names import (
    LATEST,
    PRODUCTION,
    validate_alias,
    validate_name,
    validate_version,
)
from model_store._verify import FolderReader, verify_version


def default_who() -> str:
    """``$USER@hostname``, for the ``who`` of an alias change."""
    try:
        user = os.environ.get("USER") or getpass.getuser()
    except (KeyError, OSError):
        user = "unknown"
    return f"{user}@{socket.gethostname()}"


class AliasOps(StoreBase, AliasQueries):
    """Named pointers to versions, and their logged history."""

    def aliases(self, name: str) -> dict[str, int]:
        """The set aliases of ``name`` (``latest`` is computed, so not included)."""
        return read_aliases(self._model_dir(name) / ALIASES, name)

    def aliases_from_history(self, name: str) -> dict[str, int]:
        """The alias map replayed from ``history.jsonl`` (``IntegrityError`` if it is bad)."""
        return replay(read_history(self._model_dir(name) / HISTORY, name))

    def history(self, name: str, alias: str | None = None) -> list[AliasChange]:
        """Every alias change of ``name`` (or of one alias), oldest first."""
        model_dir = self._model_dir(name)
        if alias is not None:
            validate_alias(alias)
        entries = read_history(model_dir / HISTORY, name)
        return [e for e in entries if alias is None or e.alias == alias]

    def set_alias(
        self, name: str, alias: str, version: int, *, who: str | None = None
    ) -> AliasChange:
        """Point ``alias`` at an existing version (not logged when it already points there)."""
        validate_name(name)
        if validate_alias(alias) == LATEST:
            raise AliasError(f"{name}: 'latest' is computed and cannot be set", name=name)
        validate_version(version)
        model_dir = self._model_dir(name)
        with locked(model_dir):
            self._check_target(name, version)
            return self._change(name, alias, version, who)

    def promote(
        self, name: str, version: int, *, alias: str = PRODUCTION, who: str | None = None
    ) -> AliasChange:
        """``set_alias`` with ``production`` as the default alias."""
        return self.set_alias(name, alias, version, who=who)

    def remove_alias(self, name: str, alias: str, *, who: str | None = None) -> AliasChange:
        """Unset an alias (logged with ``to: null``; ``rollback`` restores it)."""
        validate_name(name)
        validate_alias(alias)
        with locked(self._model_dir(name)):
            if alias not in self._set_aliases(name):
                raise AliasNotFoundError(f"model {name} has no alias {alias!r}", name=name)
            return self._change(name, alias, None, who)

    def rollback(
        self, name: str, alias: str = PRODUCTION, *, who: str | None = None
    ) -> AliasChange:
        """Move ``alias`` back to where it pointed before its last change (logged too).

        Rolling back twice returns to where it started: each rollback is a change.
        """
        validate_name(name)
        validate_alias(alias)
        model_dir = self._model_dir(name)
        with locked(model_dir):
            target = rollback_target(name, alias, read_history(model_dir / HISTORY, name))
            self._check_target(name, target)
            return self._change(name, alias, target, who)

    def _check_target(self, name: str, version: int) -> None:
        """An alias only ever moves to a version that exists and verifies (every file)."""
        folder = self._version_dir(name, version)
        verify_version(FolderReader(folder), name, version)[0].raise_for_problems()

    def _set_aliases(self, name: str) -> dict[str, int]:
        """The alias map as the history says (the truth); the caller holds the lock."""
        return replay(read_history(self.root / name / HISTORY, name))

    def _change(self, name: str, alias: str, to: int | None, who: str | None) -> AliasChange:
        """Log and apply one alias change; the caller holds the lock."""
        model_dir = self.root / name
        state = self._set_aliases(name)
        change = AliasChange(
            time=utc_now(), alias=alias, from_=state.get(alias), to=to, who=who or default_who()
        )
        if change.from_ != to:
            append_history(model_dir / HISTORY, change)
            if to is None:
                state.pop(alias, None)
            else:
                state[alias] = to
        write_aliases(model_dir / ALIASES, state)
        return change
