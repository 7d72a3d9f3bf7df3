"""Aliases and their history: ``aliases.json`` now, ``history.jsonl`` ever since.

``history.jsonl`` is the source of truth: one JSON line per change,
``{time, alias, from, to, who}``, appended and fsynced *before*
``aliases.json`` is rewritten. ``aliases.json`` is the snapshot readers use;
each change recomputes it by replaying the log, so a crash between the two
writes is healed by the next change, and a half-written last line (a crash
mid-append) is ignored when read and cut off before the next append.
"""

from __future__ import annotations

import json
import os
from datetime import datetime
from pathlib import Path
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from model_store._exceptions import IntegrityError
from model_store._fs import append_durable, atomic_write
from model_store._manifest import UtcDatetime
from model_store._names import validate_alias

ALIASES = "aliases.json"
HISTORY = "history.jsonl"

AliasName = Annotated[str, AfterValidator(validate_alias)]
_ALIAS_MAP = TypeAdapter(dict[AliasName, Annotated[int, Field(ge=1)]])


class AliasChange(BaseModel):
    """One line of ``history.jsonl``: ``alias`` moved ``from`` → ``to`` (None: unset)."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_by_name=True)

    time: UtcDatetime
    alias: AliasName
    from_: int | None = Field(alias="from")
    to: int | None
    who: str

    def to_line(self) -> bytes:
        return (self.model_dump_json(by_alias=True) + "\n").encode()

    def to_dict(self) -> dict[str, object]:
        return dict(self.model_dump(mode="json", by_alias=True))


def read_history(path: Path, model: str) -> list[AliasChange]:
    """Every change in file order; a torn last line is skipped, any other bad line raises."""
    try:
        lines = path.read_bytes().split(b"\n")
    except FileNotFoundError:
        return []
    entries: list[AliasChange] = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            entries.append(AliasChange.model_validate_json(line))
        except ValidationError as error:
            if number == len(lines):  # no newline after it: the append was cut short
                break
            reason = error.errors()[0]["msg"]
            raise IntegrityError(
                f"{model}: {HISTORY} line {number} is not a valid entry: {reason}",
                name=model,
                file=HISTORY,
            ) from error
    return entries


def append_history(path: Path, change: AliasChange) -> None:
    """Append one change durably, first cutting off a torn last line if there is one."""
    if path.exists():
        data = path.read_bytes()
        if data and not data.endswith(b"\n"):
            with open(path, "r+b") as out:
                out.truncate(data.rfind(b"\n") + 1)
                out.flush()
                os.fsync(out.fileno())
    append_durable(path, change.to_line())


def replay(entries: list[AliasChange]) -> dict[str, int]:
    """The alias map the log describes (its last state)."""
    state: dict[str, int] = {}
    for entry in entries:
        if entry.to is None:
            state.pop(entry.alias, None)
        else:
            state[entry.alias] = entry.to
    return dict(sorted(state.items()))


def read_aliases(path: Path, model: str) -> dict[str, int]:
    """The current alias map from ``aliases.json`` ({} when none was ever set)."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return {}
    try:
        return _ALIAS_MAP.validate_json(raw)
    except ValidationError as error:
        raise IntegrityError(
            f"{model}: {ALIASES} is not a valid alias map: {error.errors()[0]['msg']}",
            name=model,
            file=ALIASES,
        ) from error


def write_aliases(path: Path, aliases: dict[str, int]) -> None:
    atomic_write(path, (json.dumps(dict(sorted(aliases.items())), indent=2) + "\n").encode())


def alias_at(entries: list[AliasChange], alias: str, when: datetime) -> int | None:
    """The version ``alias`` pointed at, at time ``when`` (None: not set then)."""
    version: int | None = None
    for entry in entries:
        if entry.alias == alias and entry.time <= when:
            version = entry.to
    return version
