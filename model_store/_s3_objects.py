"""The few object-storage calls the S3 backend makes, through boto3, with errors mapped.

Configured the way every AWS tool is: ``AWS_ENDPOINT_URL`` (an S3-compatible
server such as SeaweedFS or MinIO; unset: AWS itself), ``AWS_ACCESS_KEY_ID``,
``AWS_SECRET_ACCESS_KEY``, ``AWS_REGION`` (default ``us-east-1``). Path-style
addressing, so ``http://127.0.0.1:8333`` works without wildcard DNS.

Conditional writes are the only synchronisation: ``If-None-Match: *`` creates
a key only if it does not exist (version claims, history entries, the
manifest), ``If-Match: <etag>`` replaces an object only if nobody changed
it since it was read (the alias object). A refused condition (412, or 409
when two conditional writes collide) raises :class:`PreconditionFailed`;
a server that cannot be reached raises ``StoreUnavailableError``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import boto3
from botocore.config import Config
from botocore.exceptions import BotoCoreError, ClientError

from model_store._exceptions import StoreUnavailableError

if TYPE_CHECKING:
    from mypy_boto3_s3 import S3Client

CHUNK = 1 << 20
# Files are uploaded a part at a time: at most one part is in memory (S3's minimum part is
# 5 MiB; 8 MiB parts take a 200 MB file in 25 requests).
PART = 8 << 20
_MISSING = {"404", "NoSuchKey", "NotFound"}
_PRECONDITION = {"412", "PreconditionFailed", "409", "ConditionalRequestConflict"}
_RANGE = {"416", "InvalidRange"}


class PreconditionFailed(Exception):
    """A conditional write was refused: the key exists, or its ETag moved."""


class RangeNotSatisfiable(Exception):
    """A ranged read past the end (S3's answer to any range of an empty object)."""


@dataclass(frozen=True)
class Obj:
    data: bytes
    etag: str


def make_client() -> S3Client:
    """A boto3 S3 client from the standard AWS environment variables (one per setting)."""
    region = os.environ.get("AWS_REGION") or os.environ.get("AWS_DEFAULT_REGION") or "us-east-1"
    return _client(
        os.environ.get("AWS_ENDPOINT_URL") or None,
        region,
        os.environ.get("AWS_ACCESS_KEY_ID"),
        os.environ.get("AWS_SECRET_ACCESS_KEY"),
    )


@functools.lru_cache(maxsize=8)
def _client(endpoint: str | None, region: str, key: str | None, secret: str | None) -> S3Client:
    """Clients are thread-safe and slow to make (~0.1 s): one per configuration, reused."""
    config = Config(
        retries={"max_attempts": 3, "mode": "standard"},
        connect_timeout=2,
        read_timeout=15,
        s3={"addressing_style": "path"},
        # Only the checksums S3 requires: S3-compatible servers differ on the newer trailers.
        request_checksum_calculation="when_required",
        response_checksum_validation="when_required",
    )
    client: S3Client = boto3.session.Session().client(
        "s3",
        endpoint_url=endpoint,
        region_name=region,
        aws_access_key_id=key,
        aws_secret_access_key=secret,
        config=config,
    )
    return client


def _code(error: ClientError) -> str:
    return str(error.response.get("Error", {}).get("Code", ""))


def _status(error: ClientError) -> str:
    return str(error.response.get("ResponseMetadata", {}).get("HTTPStatusCode", ""))


class Objects:
    """One bucket (and key prefix) of an object store."""

    def __init__(self, client: S3Client, bucket: str, prefix: str) -> None:
        self.client, self.bucket, self.prefix = client, bucket, prefix

    @property
    def url(self) -> str:
        return f"s3://{self.bucket}/{self.prefix}".rstrip("/")

    def _fail(self, error: Exception, key: str) -> StoreUnavailableError:
        if isinstance(error, ClientError):
            code = _code(error)
            if code == "NoSuchBucket":
                return StoreUnavailableError(f"bucket {self.bucket!r} does not exist ({self.url})")
            return StoreUnavailableError(f"{self.url}: {key}: {code or _status(error)}: {error}")
        return StoreUnavailableError(f"object store {self.url} unavailable: {error}")

    def _call(self, key: str, method: str, **kwargs: Any) -> Any:
        try:
            return getattr(self.client, method)(Bucket=self.bucket, **kwargs)
        except ClientError as error:
            if _code(error) in _RANGE or _status(error) in _RANGE:
                raise RangeNotSatisfiable(key) from error
            if _code(error) in _PRECONDITION or _status(error) in _PRECONDITION:
                raise PreconditionFailed(key) from error
            if _code(error) in _MISSING or _status(error) == "404":
                if _code(error) == "NoSuchBucket":
                    raise self._fail(error, key) from error
                raise FileNotFoundError(key) from error
            raise self._fail(error, key) from error
        except BotoCoreError as error:
            raise self._fail(error, key) from error

    def key(self, relative: str) -> str:
        return f"{self.prefix}{relative}"

    def bucket_exists(self) -> bool:
        try:
            self.client.head_bucket(Bucket=self.bucket)
        except ClientError as error:
            if _code(error) in {"404", "NoSuchBucket", "NotFound"}:
                return False
            raise self._fail(error, "") from error
        except BotoCoreError as error:
            raise self._fail(error, "") from error
        return True

    def get(self, relative: str) -> Obj | None:
        """The whole object and its ETag, None when it does not exist."""
        try:
            reply = self._call(relative, "get_object", Key=self.key(relative))
            return Obj(reply["Body"].read(), str(reply["ETag"]))
        except FileNotFoundError:
            return None

    def stream(self, relative: str) -> Iterator[bytes]:
        """The object's bytes in chunks (``FileNotFoundError`` when it does not exist).

        A multipart download: ranged GETs of one part (``PART``) each, read a chunk
        at a time, so no file is held whole and no request outlives one part. Every
        part after the first must come from the same object (``If-Match`` on the
        first part's ETag): an object rewritten midway is refused, never spliced.
        """
        start, etag = 0, None
        while True:
            kwargs: dict[str, Any] = {
                "Key": self.key(relative),
                "Range": f"bytes={start}-{start + PART - 1}",
            }
            if etag is not None:
                kwargs["IfMatch"] = etag
            try:
                reply = self._call(relative, "get_object", **kwargs)
            except RangeNotSatisfiable:
                if start == 0:
                    return  # any range of an empty object is past its end
                raise StoreUnavailableError(f"{self.url}: {relative} shrank while read") from None
            except PreconditionFailed as error:
                raise StoreUnavailableError(
                    f"{self.url}: {relative} was rewritten while it was read"
                ) from error
            etag = str(reply["ETag"])
            ranged = str(reply.get("ContentRange") or "")
            # "bytes 0-8388607/200000000"; none: the server sent the whole object
            total = int(ranged.rpartition("/")[2]) if "/" in ranged else None
            body, before = reply["Body"], start
            try:
                while chunk := body.read(CHUNK):
                    start += len(chunk)
                    yield chunk
            except BotoCoreError as error:
                raise self._fail(error, relative) from error
            finally:
                body.close()
            if total is None or start >= total:
                return
            if start == before:  # an empty part before the end: never loop on it
                raise StoreUnavailableError(f"{self.url}: {relative}: empty part at {start}")

    def put(
        self, relative: str, data: bytes, *, create: bool = False, if_match: str | None = None
    ) -> str:
        """Write an object; ``create``: only if absent; ``if_match``: only if its ETag is this."""
        kwargs: dict[str, Any] = {"Key": self.key(relative), "Body": data}
        if create:
            kwargs["IfNoneMatch"] = "*"
        if if_match is not None:
            kwargs["IfMatch"] = if_match
        reply = self._call(relative, "put_object", **kwargs)
        return str(reply.get("ETag", ""))

    def upload(self, relative: str, path: Path) -> tuple[int, str]:
        """Stream a local file into an object, hashing what is sent: ``(size, sha256)``.

        A file up to one part is one PUT; a larger one is a multipart upload, read
        and sent one part at a time, so a file is never held whole in memory. An
        upload that fails midway is aborted (its parts are dropped); the version's
        manifest is written only after every file, so nothing half-sent is visible.
        """
        digest, size = hashlib.sha256(), 0
        with open(path, "rb") as source:
            part = source.read(PART)
            digest.update(part)
            size += len(part)
            if len(part) < PART:
                self._call(relative, "put_object", Key=self.key(relative), Body=part)
                return size, digest.hexdigest()
            started = self._call(relative, "create_multipart_upload", Key=self.key(relative))
            upload_id = str(started["UploadId"])
            try:
                parts: list[dict[str, Any]] = []
                while part:
                    reply = self._call(
                        relative,
                        "upload_part",
                        Key=self.key(relative),
                        UploadId=upload_id,
                        PartNumber=len(parts) + 1,
                        Body=part,
                    )
                    parts.append({"ETag": reply["ETag"], "PartNumber": len(parts) + 1})
                    part = source.read(PART)
                    digest.update(part)
                    size += len(part)
                self._call(
                    relative,
                    "complete_multipart_upload",
                    Key=self.key(relative),
                    UploadId=upload_id,
                    MultipartUpload={"Parts": parts},
                )
            except BaseException:
                with contextlib.suppress(Exception):  # the first error is the one to report
                    self.client.abort_multipart_upload(
                        Bucket=self.bucket, Key=self.key(relative), UploadId=upload_id
                    )
                raise
        return size, digest.hexdigest()

    def delete(self, relative: str) -> None:
        self._call(relative, "delete_object", Key=self.key(relative))

    def list(self, relative: str, *, folders: bool = False) -> list[str]:
        """Keys under ``relative`` (a "folder" ending in '/'), relative to it.

        ``folders``: the immediate sub-folders instead (names, without '/').
        Listing only enumerates; which version or model is meant is decided by
        exact keys (a canonical number, a name), never by a prefix match.
        """
        found: list[str] = []
        token: str | None = None
        base = self.key(relative)
        while True:
            kwargs: dict[str, Any] = {"Prefix": base}
            if folders:
                kwargs["Delimiter"] = "/"
            if token:
                kwargs["ContinuationToken"] = token
            reply = self._call(relative, "list_objects_v2", **kwargs)
            if folders:
                found += [
                    p["Prefix"][len(base) :].rstrip("/") for p in reply.get("CommonPrefixes", [])
                ]
            else:
                found += [o["Key"][len(base) :] for o in reply.get("Contents", [])]
            if not reply.get("IsTruncated"):
                return found
            token = reply.get("NextContinuationToken")
