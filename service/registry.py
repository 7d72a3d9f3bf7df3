"""Which versions are loaded, which one answers by default, and how that changes.

Per served model the registry keeps a snapshot of the store (versions,
aliases, manifests), one *default* :class:`LoadedModel` — ``production`` if
that alias is set, else ``latest`` — and a small LRU of other versions loaded
on demand (``?version=`` / ``?alias=``).

:meth:`ModelRegistry.refresh` is the hot reload, run by the watcher every
poll interval and by the alias endpoint right after a promotion: when the
store's default moves, the new version is loaded, verified and warmed up in
a worker thread while the old one keeps answering, then the default slot is
swapped with one assignment on the event loop. A request holds the
:class:`LoadedModel` it resolved for its whole life, so requests in flight
finish on the version they started with. A version that fails to load is
never served; the failure is logged, counted in ``/metrics`` and not retried
before ``reload_retry_s``.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

import anyio.to_thread

from model_store import LATEST, PRODUCTION, Store, StoreError
from service.failures import (
    IN_THE_LOG,
    InvalidInput,
    NotFound,
    Unavailable,
    public,
    version_not_found,
)
from service.metrics import Metrics
from service.model_memory import ModelMemory
from service.runtime import LoadedModel
from service.served import Served, keep, make_room
from service.settings import Settings
from service.snapshot import needs_history, note_aliases, read_snapshot
from service.version_loader import VersionLoader

log = logging.getLogger("gnet.registry")


class ModelRegistry:
    """The loaded models of one app (see the module docstring)."""

    def __init__(self, store: Store, settings: Settings, metrics: Metrics) -> None:
        self.store = store
        self.settings = settings
        self.metrics = metrics
        self.models: dict[str, Served] = {}
        self.initialised = False
        self._refresh_lock = asyncio.Lock()
        self._store_errors: dict[str, str] = {}
        self._listed_at: dict[str, float] = {}  # model → when an unknown version listed it
        self.memory = ModelMemory(settings.model_memory_mb)
        self.loader = VersionLoader(store, settings, metrics, self.memory)
        # (model, version) of every live sequence: set by the engine's owner (assembly.py)
        self.sequence_pins: Callable[[], set[tuple[str, int]]] = set

    # -- readiness --------------------------------------------------------------

    def wanted(self) -> list[str]:
        """The models this replica should serve: GNET_MODELS, else those in the store
        (one whose aliases cannot be read included: it is reported, not dropped)."""
        found = [n for n in self._store_errors if n != "*" and n not in self.models]
        return list(self.settings.models or [*self.models, *found])

    def warm(self, name: str) -> bool:
        served = self.models.get(name)
        return served is not None and served.default is not None

    @property
    def ready(self) -> bool:
        """Per model: ready once at least one wanted model is warm and every model of
        GNET_REQUIRED_MODELS is; one bad model of several does not take the replica out
        (``/readyz`` names it), unless it is the only one or the operator requires it."""
        wanted = self.wanted()
        required = self.settings.required_models
        return (
            self.initialised
            and any(self.warm(n) for n in wanted)
            and all(self.warm(n) for n in required)
        )

    # -- hot reload -------------------------------------------------------------

    async def refresh_all(self) -> None:
        """One watcher tick: re-read the store and move every default that moved."""
        async with self._refresh_lock:
            names = self.settings.models
            if not names:
                try:
                    names = await anyio.to_thread.run_sync(self.store.models)
                except StoreError as error:  # e.g. the bucket is missing: say so in /readyz
                    self._note_store_error("*", error)
                    names = list(self.models)
                else:
                    self._store_errors.pop("*", None)
        for name in names:
            try:
                await self.refresh(name)
            except Exception as error:  # one model's bad store must not stop the others'
                self._note_store_error(name, error)
        self.initialised = True
        self.metrics.ready.set(1 if self.ready else 0)

    def _note_store_error(self, name: str, error: Exception) -> None:
        """Logged once with its text (an unexpected one as an error, with its traceback);
        /readyz says only its kind (``failures.public``)."""
        if self._store_errors.get(name) != public(error):
            self._store_errors[name] = public(error)
            if isinstance(error, StoreError):
                log.warning("cannot read %s from the store: %s", name, error)
            else:
                log.error("cannot refresh %s: %r", name, error, exc_info=error)

    async def refresh(self, name: str) -> None:
        """Re-read one model; load its new default outside the lock, swap it in under it.

        A slow load (verify, open, warm up) holds only its own version's load
        lock, so requests for other versions, and other models' refreshes, never
        wait behind it.
        """
        async with self._refresh_lock:
            target = await self._reread(name)
        if target is None:
            return
        served = self.models[name]
        model = served.others.get(target) or await self._try_load(served, target)
        if model is None and served.default is None and PRODUCTION not in served.aliases:
            model = await self._last_good(served, target)
        if model is None:
            return
        async with self._refresh_lock:
            if served.target == target and (served.default is None or served.default is not model):
                self._swap(served, model)

    async def _last_good(self, served: Served, refused: int) -> LoadedModel | None:
        """With no alias and nothing served yet, the newest version that loads, when the
        latest was refused (a corrupt newest version must not keep an older one out)."""
        for version in sorted((v for v in served.versions if v < refused), reverse=True)[:3]:
            model = await self._try_load(served, version)
            if model is not None:
                log.warning(
                    "serving %s:%s: the latest, %s:%s, was refused",
                    served.name,
                    version,
                    served.name,
                    refused,
                    extra={"fields": {"model": served.name, "version": version}},
                )
                return model
        return None

    async def _reread(self, name: str) -> int | None:
        """Update the snapshot of ``name``; the version to load as its default, if it moved."""
        served = self.models.get(name)
        known = served.manifests if served else {}
        try:
            snap = await anyio.to_thread.run_sync(
                read_snapshot, self.store, name, known, needs_history(served)
            )
        except StoreError as error:
            # Not (or no longer) in the store, or its aliases are unreadable: keep what is
            # loaded, and say so once rather than every tick.
            self._note_store_error(name, error)
            return None
        if self._store_errors.pop(name, None) is not None:
            log.info("%s readable in the store again", name)
        if served is None:
            served = self.models[name] = Served(name)
        served.versions, served.manifests = snap.versions, snap.manifests
        note_aliases(served, snap)
        target = served.target
        if target is None or (served.default is not None and served.default.version == target):
            return None
        return target

    def _swap(self, served: Served, model: LoadedModel) -> None:
        served.others.pop(model.version, None)
        previous, served.default = served.default, model  # the swap: one assignment
        self.metrics.serving_version.labels(served.name).set(model.version)
        was = previous.version if previous else None
        log.info(
            "serving %s:%s (was %s)",
            served.name,
            model.version,
            was,
            extra={"fields": {"model": served.name, "version": model.version, "previous": was}},
        )
        if previous is not None:
            self._keep(served, previous)

    # -- loading ----------------------------------------------------------------

    def _keep(self, served: Served, model: LoadedModel) -> None:
        keep(served, model, self.settings.max_loaded_versions, self.sequence_pins())

    def _make_room(self, served: Served, version: int) -> None:
        make_room(self.models, served, version, self.memory, self.sequence_pins())

    async def _try_load(self, served: Served, version: int) -> LoadedModel | None:
        """Load one version, or record why not; None if it failed (now or recently)."""
        return await self.loader.load(served, version)

    # -- look-up ----------------------------------------------------------------

    def served(self, name: str) -> Served:
        served = self.models.get(name)
        if served is None:
            raise NotFound(
                f"no model {name!r} is served",
                code="model_not_found",
                field="name",
                allowed=sorted(self.models),
            )
        return served

    async def get(
        self, name: str, version: int | None = None, alias: str | None = None
    ) -> LoadedModel:
        """The version a request asked for; the default one when it named none.

        ``alias=production`` (and ``latest`` while production is unset) is the
        default slot: the last version that loaded and warmed up, which keeps
        answering while a newer target is refused.
        """
        served = self.served(name)
        if version is not None and alias is not None:
            raise InvalidInput("give a version or an alias, not both", field="alias")
        default_alias = PRODUCTION if PRODUCTION in served.aliases else LATEST
        if version is None and alias in (None, default_alias):
            if served.default is None:
                refused = served.refusal()
                raise Unavailable(
                    f"model {name!r} has no version loaded yet"
                    + (f" ({refused})" if refused else ""),
                    retry_after_s=1,
                )
            return served.default
        if alias is not None:
            version = served.alias_version(alias)
        assert version is not None
        if served.default is not None and served.default.version == version:
            return served.default
        if version in served.others:
            served.others.move_to_end(version)
            return served.others[version]
        # Published since the last poll? A cheap listing first, a refresh only if so; at
        # most one listing per model per poll interval, so that unknown ?version= values
        # (a LIST on S3 each) cost the store nothing more than the watcher does.
        if (
            version not in served.versions
            and self._may_list(name)
            and version in await anyio.to_thread.run_sync(self._versions_now, name)
        ):
            await self.refresh(name)
        if version not in served.versions:
            raise version_not_found(name, version, served.versions)
        self._make_room(served, version)
        model = await self._try_load(served, version)
        if model is None:
            reason = served.failed.get(version, (0.0, f"load failed; {IN_THE_LOG}"))[1]
            raise Unavailable(f"{name}:{version} cannot be served ({reason})")
        self._keep(served, model)
        return model

    def pinned_versions(self) -> set[tuple[str, int]]:
        """The default versions and those being loaded now (what a cache must not evict)."""
        pins = {(n, s.default.version) for n, s in list(self.models.items()) if s.default}
        return pins | self.loader.loading()

    def store_problems(self) -> dict[str, str]:
        """Model → why the store could not be read for it on the last poll."""
        return dict(self._store_errors)

    def _may_list(self, name: str) -> bool:
        now = time.monotonic()
        if now - self._listed_at.get(name, -float("inf")) < self.settings.reload_interval_s:
            return False
        self._listed_at[name] = now
        return True

    def _versions_now(self, name: str) -> list[int]:
        try:
            return self.store.versions(name)
        except StoreError:
            return []
