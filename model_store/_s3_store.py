"""``S3Store``: the model store in an S3 bucket (``s3://bucket/prefix``), same guarantees.

::

    <prefix>/<name>/claims/<N>                     version number N taken (create-only)
    <prefix>/<name>/versions/<N>/<files …>         uploaded first
    <prefix>/<name>/versions/<N>/manifest.sha256
    <prefix>/<name>/versions/<N>/manifest.json     written last: N is visible from here on
    <prefix>/<name>/aliases.json                   moved with If-Match on its ETag
    <prefix>/<name>/history/<seq>.json             one object per alias change

Publishing is in ``_s3_publish``, aliases in ``_s3_aliases``, the boto3 calls
in ``_s3_objects``. Exact keys decide everything: version N is visible when
the key ``…/versions/N/manifest.json`` exists (N in canonical decimal), a
model exists when it has a claim; listings only enumerate, so ``model-1``
never matches ``model-10`` and ``versions/1`` never ``versions/10``.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Iterator, Mapping
from datetime import timedelta
from typing import Any
from urllib.parse import urlsplit

from model_store._exceptions import (
    CorruptManifestError,
    InvalidNameError,
    MissingFileError,
    ModelNotFoundError,
    VersionInUseError,
    VersionNotFoundError,
)
from model_store._history import AliasChange
from model_store._manifest import MANIFEST, Manifest
from model_store._names import LATEST, PRODUCTION, validate_name, validate_version
from model_store._publish import Sources, check_fields, collect_sources
from model_store._reading import verified_chunks
from model_store._resolved import ResolvedVersion
from model_store._s3_aliases import S3AliasOps
from model_store._s3_objects import Objects, make_client
from model_store._s3_publish import claim_body, claimed, collect, owner_tag
from model_store._s3_publish import publish as _publish
from model_store._staging import GcReport
from model_store._verify import VerifyReport, read_manifest, verify_version

_BUCKET = re.compile(r"[a-z0-9][a-z0-9.-]{1,61}[a-z0-9]")
_VISIBLE = re.compile(r"([1-9][0-9]*)/manifest\.json")


class S3Reader:
    """One version's objects, as the integrity checks see them."""

    def __init__(self, objects: Objects, base: str) -> None:
        self.objects, self.base = objects, base

    def read(self, relative: str) -> bytes | None:
        found = self.objects.get(self.base + relative)
        return found.data if found else None

    def listing(self) -> dict[str, bool]:
        return dict.fromkeys(self.objects.list(self.base), True)

    def hash(self, relative: str) -> tuple[int, str]:
        digest, size = hashlib.sha256(), 0
        for chunk in self.objects.stream(self.base + relative):
            digest.update(chunk)
            size += len(chunk)
        return size, digest.hexdigest()


class S3Store(S3AliasOps):
    """A versioned model registry in an S3-compatible bucket (see the module docstring)."""

    def __init__(self, objects: Objects) -> None:
        self.objects = objects

    @classmethod
    def from_url(cls, url: str) -> S3Store:
        """``s3://bucket`` or ``s3://bucket/some/prefix``; AWS_* variables configure the client."""
        parts = urlsplit(url)
        bucket, prefix = parts.netloc, parts.path.strip("/")
        if parts.scheme != "s3" or not _BUCKET.fullmatch(bucket) or ".." in bucket:
            raise InvalidNameError(f"invalid store URL {url!r}: use s3://bucket[/prefix]")
        for part in prefix.split("/") if prefix else []:
            if part in ("", ".", "..") or not re.fullmatch(r"[A-Za-z0-9._-]+", part):
                raise InvalidNameError(f"invalid prefix {prefix!r} in store URL {url!r}")
        return cls(Objects(make_client(), bucket, f"{prefix}/" if prefix else ""))

    def __repr__(self) -> str:
        return f"S3Store({self.url!r})"

    @property
    def url(self) -> str:
        return self.objects.url

    def exists(self) -> bool:
        return self.objects.bucket_exists()

    @property
    def offline(self) -> str | None:
        """Reads go to the bucket itself (an outage raises ``StoreUnavailableError``)."""
        return None

    # -- look-ups -----------------------------------------------------------------

    def models(self) -> list[str]:
        found = []
        for entry in self.objects.list("", folders=True):
            try:
                validate_name(entry)
            except InvalidNameError:
                continue
            if claimed(self.objects, entry):
                found.append(entry)
        return sorted(found)

    def _require_model(self, name: str) -> None:
        validate_name(name)
        if not claimed(self.objects, name):
            raise ModelNotFoundError(
                f"no model {name!r} in store {self.url}; models: {self.models()}", name=name
            )

    def versions(self, name: str) -> list[int]:
        self._require_model(name)
        keys = self.objects.list(f"{name}/versions/")
        return sorted(int(m[1]) for k in keys if (m := _VISIBLE.fullmatch(k)))

    def _base(self, name: str, version: int) -> str:
        validate_version(version)
        if self.objects.get(f"{name}/versions/{version}/{MANIFEST}") is None:
            raise VersionNotFoundError(
                f"model {name} has no version {version}; versions: {self.versions(name)}",
                name=name,
                version=version,
            )
        return f"{name}/versions/{version}/"

    def _check_target(self, name: str, version: int) -> None:
        self.verify(name, version).raise_for_problems()

    # -- resolve, verify, read ------------------------------------------------------

    def resolve(
        self,
        name: str,
        version: int | None = None,
        alias: str | None = None,
        *,
        verify: bool = True,
    ) -> ResolvedVersion:
        """As ``ModelStore.resolve``: by number, by alias, else production, else latest."""
        validate_name(name)
        if version is not None and alias is not None:
            raise InvalidNameError(f"{name}: give a version or an alias, not both", name=name)
        if version is None:
            if alias is None:
                alias = PRODUCTION if PRODUCTION in self.aliases(name) else LATEST
            version = self.version_of(name, alias)
        self._require_model(name)
        base = self._base(name, validate_version(version))
        reader = S3Reader(self.objects, base)
        if verify:
            report, manifest = verify_version(reader, name, version)
            report.raise_for_problems()
        else:
            manifest, problems = read_manifest(reader, name, version)
            VerifyReport(name, version, problems=problems).raise_for_problems()
        if manifest is None:  # pragma: no cover - a report without problems has a manifest
            raise CorruptManifestError(f"{name}:{version}: no manifest", name=name)
        return ResolvedVersion(manifest, f"{self.url}/{base}".rstrip("/"), alias)

    def load(
        self, name: str, version: int | None = None, alias: str | None = None
    ) -> ResolvedVersion:
        return self.resolve(name, version, alias, verify=True)

    def manifest(self, name: str, version: int) -> Manifest:
        return self.resolve(name, version, verify=False).manifest

    def verify(self, name: str, version: int) -> VerifyReport:
        self._require_model(name)
        return verify_version(S3Reader(self.objects, self._base(name, version)), name, version)[0]

    def read_bytes(self, found: ResolvedVersion, relative: str) -> bytes:
        return b"".join(self.read_chunks(found, relative))

    def read_chunks(self, found: ResolvedVersion, relative: str) -> Iterator[bytes]:
        entry = found.entry(relative)
        key = f"{found.name}/versions/{found.version}/{relative}"
        try:
            yield from verified_chunks(
                self.objects.stream(key), found.name, found.version, relative, entry
            )
        except FileNotFoundError as error:
            raise MissingFileError(
                f"{found.name}:{found.version}: {relative}: listed in the manifest but missing",
                name=found.name,
                version=found.version,
                file=relative,
            ) from error

    # -- write ----------------------------------------------------------------------

    def publish(
        self,
        name: str,
        files: Sources,
        *,
        training: Mapping[str, Any],
        data_fingerprint: str,
        input_spec: Mapping[str, Any],
        classes: Mapping[str, list[str]],
        metrics: Mapping[str, Any] | None = None,
        onnx: Mapping[str, Any] | None = None,
        git_commit: str | None = None,
        family: str = "gnet",
        on_phase: Callable[[str], None] | None = None,
    ) -> Manifest:
        """Claim the next number, upload every file, commit with the manifest (phases:
        ``lock``, ``claimed:<N>``, ``copy:<file>``, ``manifest:<N>``, ``rename:<N>``,
        ``published:<N>``)."""
        validate_name(name)
        fields: dict[str, Any] = {
            "training": dict(training),
            "data_fingerprint": data_fingerprint,
            "input_spec": dict(input_spec),
            "classes": dict(classes),
            "metrics": dict(metrics or {}),
            "onnx": dict(onnx or {}),
            "git_commit": git_commit,
            "family": family,
        }
        check_fields(name, fields)
        sources = collect_sources(name, files)
        return _publish(self.objects, name, sources, fields, on_phase or (lambda _: None))

    def delete(
        self, name: str, version: int, *, force: bool = False, who: str | None = None
    ) -> list[AliasChange]:
        """Delete a version: aliases first (if ``force``), then its manifest, then its files."""
        self._require_model(name)
        base = self._base(name, version)
        pointing = sorted(a for a, v in self.aliases(name).items() if v == version)
        if pointing and not force:
            raise VersionInUseError(
                f"{name}:{version} is pointed at by alias {', '.join(pointing)}; "
                "move the alias first, or delete with force to remove it too",
                name=name,
                version=version,
            )
        changes = [self.remove_alias(name, alias, who=who) for alias in pointing]
        # the claim now names this process, so an interrupted delete is finished by gc
        self.objects.put(f"{name}/claims/{version}", claim_body(owner_tag("trash")))
        self.objects.delete(base + MANIFEST)  # invisible from here on
        for key in self.objects.list(base):
            self.objects.delete(base + key)
        return changes

    def gc(self, older_than: timedelta = timedelta(hours=1)) -> GcReport:
        """Remove the uploads of dead publishers (claims without a manifest) older than this."""
        return collect(self.objects, self.models(), older_than)
