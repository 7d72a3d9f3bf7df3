"""What the registry reads of one model from the store at each watcher tick: its versions,
its aliases and its manifests — and what it does when ``aliases.json`` cannot be read.

A corrupt ``aliases.json`` (issue 30: before, the model answered 404 while ``/readyz``
stayed 200) does not take the model out: the aliases last read are kept (none, at a
start: the latest verified version serves), and why is said in ``/v1/models``
(``problem``), in ``/readyz`` (``degraded``) and, once, in the log.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from model_store import IntegrityError, Manifest, Store, StoreError
from service.failures import public
from service.served import Served

log = logging.getLogger("gnet.service")


@dataclass(frozen=True)
class Snapshot:
    versions: list[int]
    aliases: dict[str, int] | None  # None: aliases.json cannot be read (``unreadable``)
    manifests: dict[int, Manifest]
    unreadable: IntegrityError | None = None


def read_snapshot(store: Store, name: str, known: dict[int, Manifest]) -> Snapshot:
    """``name``'s versions, aliases and manifests (those in ``known`` are not read again);
    a :class:`StoreError` when the model cannot be listed at all."""
    versions = store.versions(name)
    try:
        aliases: dict[str, int] | None = store.aliases(name)
        unreadable = None
    except IntegrityError as error:  # a corrupt aliases.json: the versions still serve
        aliases, unreadable = None, error
    manifests = {v: m for v, m in known.items() if v in versions}
    for version in versions:
        if version not in manifests:
            try:
                manifests[version] = store.manifest(name, version)
            except StoreError as error:
                log.warning("skipping %s:%s: %s", name, version, error)
    return Snapshot(versions, aliases, manifests, unreadable)


def note_aliases(served: Served, unreadable: IntegrityError | None) -> None:
    """Record (and log, when it changes) why ``served``'s aliases could not be read."""
    problem = None
    if unreadable is not None:
        kept = (
            f"keeping the aliases last read {served.aliases}"
            if served.aliases
            else "serving the latest verified version"
        )
        problem = f"aliases.json cannot be read ({public(unreadable)}): {kept}"
    if problem != served.problem:
        if problem is not None:
            log.warning("%s: %s: %s", served.name, problem, unreadable)
        else:
            log.info("%s: aliases.json readable again", served.name)
        served.problem = problem
