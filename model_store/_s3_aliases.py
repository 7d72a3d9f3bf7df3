"""Aliases in object storage: one alias object moved by conditional writes, one object per change.

``<name>/aliases.json`` holds ``{"seq": k, "aliases": {...}, "last": change}``
and is only ever replaced with ``If-Match: <its ETag>`` (created with
``If-None-Match: *``), so two writers who read the same state cannot both
win: the loser re-reads and tries again, up to ``RETRIES`` times, then gets
a ``ConflictError`` — an alias is never silently overwritten. ``seq``
grows with every change, so the content (and the ETag) never repeats.

The history is ``<name>/history/<seq, 12 digits>.json``, one object per
change, created with ``If-None-Match: *`` right after the alias object
moved. A writer killed between the two leaves the change in ``last``; the
next change (and every reader) fills the gap from there, as the folder
store heals ``aliases.json`` from its log. Entries are read by exact key
(1 … seq), never by listing. With the alias object garbled, ``seq`` is
unknown: the last entry is found by probing exact keys (``_last_seq``), and
the entries replay to the alias map (``aliases_from_history``).
"""

from __future__ import annotations

import contextlib
import json
import random
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from pydantic import ValidationError

from model_store._alias_queries import AliasQueries, rollback_target
from model_store._aliases import default_who
from model_store._exceptions import (
    AliasError,
    AliasNotFoundError,
    ConflictError,
    IntegrityError,
)
from model_store._history import ALIASES, AliasChange, replay
from model_store._manifest import utc_now
from model_store._names import LATEST, PRODUCTION, validate_alias, validate_name, validate_version
from model_store._s3_objects import Objects, PreconditionFailed

RETRIES = 20
MAX_SEQ = 10**12 - 1  # what 12 digits hold: the probe for the last entry stops there


@dataclass
class AliasState:
    seq: int = 0
    aliases: dict[str, int] = field(default_factory=dict)
    last: AliasChange | None = None

    def to_json(self) -> bytes:
        body: dict[str, Any] = {
            "seq": self.seq,
            "aliases": dict(sorted(self.aliases.items())),
            "last": self.last.to_dict() if self.last else None,
        }
        return (json.dumps(body, indent=2) + "\n").encode()


def history_key(name: str, seq: int) -> str:
    return f"{name}/history/{seq:012d}.json"


class S3AliasOps(AliasQueries):
    """Named pointers to versions in object storage, and their history."""

    objects: Objects

    def _require_model(self, name: str) -> None:  # the store's own look-up
        raise NotImplementedError

    def _check_target(self, name: str, version: int) -> None:
        raise NotImplementedError

    def _state(self, name: str) -> tuple[AliasState, str | None]:
        found = self.objects.get(f"{name}/{ALIASES}")
        if found is None:
            return AliasState(), None
        try:
            body = json.loads(found.data)
            last = body.get("last")
            state = AliasState(
                int(body["seq"]),
                {validate_alias(a): validate_version(v) for a, v in body["aliases"].items()},
                AliasChange.model_validate(last) if last else None,
            )
        # RecursionError: json's answer to a deeply nested body (``[`` × 100 000);
        # OverflowError: int() of a seq of 1e999. Garbage all the same, to be refused as
        # such, not to stop the caller.
        except (
            ValueError,
            KeyError,
            TypeError,
            AttributeError,
            RecursionError,
            OverflowError,
        ) as error:
            raise IntegrityError(
                f"{name}: {ALIASES} is not a valid alias object: {error}", name=name, file=ALIASES
            ) from error
        return state, found.etag

    def aliases(self, name: str) -> dict[str, int]:
        """The set aliases of ``name`` (``latest`` is computed, so not included)."""
        self._require_model(name)
        return dict(sorted(self._state(name)[0].aliases.items()))

    def alias_etag(self, name: str) -> str | None:
        """The alias object's ETag: what a poller compares to see that something moved."""
        validate_name(name)
        found = self.objects.get(f"{name}/{ALIASES}")
        return found.etag if found else None

    def aliases_from_history(self, name: str) -> dict[str, int]:
        """The alias map the history objects replay to, read without the alias object."""
        self._require_model(name)
        return replay(self._entries(name, AliasState(self._last_seq(name))))

    def _last_seq(self, name: str) -> int:
        """The number of history entries, found by exact keys alone (2·log2 n GETs).

        Entries are written in order and a missing last one is healed by the next
        change, so they are 1 … n without a gap: double until one is missing, then
        halve the interval between the last found and the first missing.
        """

        def there(seq: int) -> bool:
            return self.objects.get(history_key(name, seq)) is not None

        if not there(1):
            return 0
        found, missing = 1, 2
        while missing <= MAX_SEQ and there(missing):
            found, missing = missing, missing * 2
        missing = min(missing, MAX_SEQ + 1)
        while missing - found > 1:
            middle = (found + missing) // 2
            found, missing = (middle, missing) if there(middle) else (found, middle)
        return found

    def _entries(self, name: str, state: AliasState) -> list[AliasChange]:
        def one(seq: int) -> AliasChange | None:
            found = self.objects.get(history_key(name, seq))
            if found is None:
                return None
            try:
                return AliasChange.model_validate_json(found.data)
            except ValidationError as error:
                raise IntegrityError(
                    f"{name}: history entry {seq} is not a valid change: "
                    f"{error.errors()[0]['msg']}",
                    name=name,
                    file=history_key(name, seq),
                ) from error

        with ThreadPoolExecutor(8) as pool:
            entries = list(pool.map(one, range(1, state.seq + 1)))
        if entries and entries[-1] is None and state.last is not None:
            entries[-1] = state.last  # the writer died before its history object: heal the view
        if any(e is None for e in entries):
            missing = [i + 1 for i, e in enumerate(entries) if e is None]
            raise IntegrityError(
                f"{name}: history entries {missing} are missing", name=name, file="history"
            )
        return [e for e in entries if e is not None]

    def history(self, name: str, alias: str | None = None) -> list[AliasChange]:
        """Every alias change of ``name`` (or of one alias), oldest first."""
        self._require_model(name)
        if alias is not None:
            validate_alias(alias)
        entries = self._entries(name, self._state(name)[0])
        return [e for e in entries if alias is None or e.alias == alias]

    def set_alias(
        self, name: str, alias: str, version: int, *, who: str | None = None
    ) -> AliasChange:
        """Point ``alias`` at an existing version that verifies (not logged if already there)."""
        validate_name(name)
        if validate_alias(alias) == LATEST:
            raise AliasError(f"{name}: 'latest' is computed and cannot be set", name=name)
        validate_version(version)
        self._require_model(name)
        self._check_target(name, version)
        return self._move(name, alias, lambda state: version, who)

    def promote(
        self, name: str, version: int, *, alias: str = PRODUCTION, who: str | None = None
    ) -> AliasChange:
        """``set_alias`` with ``production`` as the default alias."""
        return self.set_alias(name, alias, version, who=who)

    def remove_alias(self, name: str, alias: str, *, who: str | None = None) -> AliasChange:
        """Unset an alias (logged with ``to: null``; ``rollback`` restores it)."""
        validate_name(name)
        validate_alias(alias)
        self._require_model(name)

        def unset(state: AliasState) -> None:
            if alias not in state.aliases:
                raise AliasNotFoundError(f"model {name} has no alias {alias!r}", name=name)

        return self._move(name, alias, unset, who)

    def rollback(
        self, name: str, alias: str = PRODUCTION, *, who: str | None = None
    ) -> AliasChange:
        """Move ``alias`` back to where it pointed before its last change (logged too)."""
        validate_name(name)
        validate_alias(alias)
        self._require_model(name)

        def previous(state: AliasState) -> int:
            target = rollback_target(name, alias, self._entries(name, state))
            self._check_target(name, target)
            return target

        return self._move(name, alias, previous, who)

    def _move(self, name: str, alias: str, target: Any, who: str | None) -> AliasChange:
        """Read the alias object, compute the change, write it back only if nobody moved it."""
        for _ in range(RETRIES):
            state, etag = self._state(name)
            self._heal(name, state)
            to = target(state)
            change = AliasChange(
                time=utc_now(),
                alias=alias,
                from_=state.aliases.get(alias),
                to=to,
                who=who or default_who(),
            )
            if change.from_ == to:
                return change
            moved = AliasState(state.seq + 1, dict(state.aliases), change)
            if to is None:
                moved.aliases.pop(alias, None)
            else:
                moved.aliases[alias] = to
            try:
                if etag is None:
                    self.objects.put(f"{name}/{ALIASES}", moved.to_json(), create=True)
                else:
                    self.objects.put(f"{name}/{ALIASES}", moved.to_json(), if_match=etag)
            except PreconditionFailed:
                time.sleep(random.uniform(0.005, 0.05))  # another writer moved it: re-read
                continue
            self._heal(name, moved)
            return change
        raise ConflictError(
            f"model {name}: alias {alias!r} kept moving under {RETRIES} attempts; not changed",
            name=name,
            alias=alias,
        )

    def _heal(self, name: str, state: AliasState) -> None:
        """Write the history object of the last change if its writer did not get to it."""
        if state.last is None:
            return
        # already there: written by its own writer, or healed before
        with contextlib.suppress(PreconditionFailed):
            self.objects.put(history_key(name, state.seq), state.last.to_line(), create=True)
