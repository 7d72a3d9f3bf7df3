"""What the registry reads of one model from the store at each watcher tick: its versions,
its aliases and its manifests — and what it does when ``aliases.json`` cannot be read.

A corrupt ``aliases.json`` (issue 30: before, the model answered 404 while ``/readyz``
stayed 200) does not take the model out. Its aliases are then, first to last (issue 35):
the aliases last read, while the service runs; else those the store's history replays to
(``history.jsonl``, the S3 store's history objects: the source of truth, which a garbled
snapshot leaves intact — so a replica started then still serves the promoted version);
else none, and the latest verified version serves. Which one, and why, is said in
``/v1/models`` (``problem``), in ``/readyz`` (``degraded``) and, once, in the log.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from model_store import IntegrityError, Manifest, Store, StoreError
from service.failures import public
from service.served import Served

log = logging.getLogger("gnet.service")

SNAPSHOT, HISTORY = "aliases.json", "history"  # where Served.aliases came from


@dataclass(frozen=True)
class Snapshot:
    versions: list[int]
    aliases: dict[str, int] | None  # None: aliases.json cannot be read (``unreadable``)
    manifests: dict[int, Manifest]
    unreadable: IntegrityError | None = None
    from_history: dict[str, int] | None = None  # asked only when nothing was read before
    history_error: StoreError | None = None


def needs_history(served: Served | None) -> bool:
    """Whether the history is worth reading should aliases.json be unreadable: not while
    aliases read before are kept (the history is a GET per change ever made on S3)."""
    return served is None or served.aliases_from is None


def read_snapshot(
    store: Store, name: str, known: dict[int, Manifest], history: bool = True
) -> Snapshot:
    """``name``'s versions, aliases and manifests (those in ``known`` are not read again);
    a :class:`StoreError` when the model cannot be listed at all."""
    versions = store.versions(name)
    from_history, history_error = None, None
    try:
        aliases: dict[str, int] | None = store.aliases(name)
        unreadable = None
    except IntegrityError as error:  # a corrupt aliases.json: the versions still serve
        aliases, unreadable = None, error
        if history:
            try:
                from_history = store.aliases_from_history(name)
            except StoreError as also:  # the latest verified version, then
                history_error = also
    manifests = {v: m for v, m in known.items() if v in versions}
    for version in versions:
        if version not in manifests:
            try:
                manifests[version] = store.manifest(name, version)
            except StoreError as error:
                log.warning("skipping %s:%s: %s", name, version, error)
    return Snapshot(versions, aliases, manifests, unreadable, from_history, history_error)


def note_aliases(served: Served, snap: Snapshot) -> None:
    """Take ``snap``'s aliases into ``served`` (or keep those it has, see the module
    docstring), and record (and log, when it changes) why, if not from aliases.json."""
    problem = None
    if snap.aliases is not None:
        served.aliases, served.aliases_from = snap.aliases, SNAPSHOT
    elif snap.unreadable is not None:
        if snap.from_history is not None:
            served.aliases, served.aliases_from = snap.from_history, HISTORY
        why = f"aliases.json cannot be read ({public(snap.unreadable)})"
        if snap.history_error is not None:
            why += f", nor its history ({public(snap.history_error)})"
        problem = f"{why}: {_served_from(served)}"
    if problem != served.problem:
        if problem is not None:
            also = f"; history: {snap.history_error}" if snap.history_error else ""
            log.warning("%s: %s: %s%s", served.name, problem, snap.unreadable, also)
        else:
            log.info("%s: aliases.json readable again", served.name)
        served.problem = problem


def _served_from(served: Served) -> str:
    source = {
        SNAPSHOT: "keeping the aliases last read",
        HISTORY: "the aliases replayed from the store's history",
    }.get(served.aliases_from or "")
    if source is None:
        return "serving the latest verified version"
    if not served.aliases:
        return f"{source} (none set): serving the latest verified version"
    return f"{source} {served.aliases}"
