"""What the ``/demo`` page may read from disk: its own files, examples, keyframe images.

Only names this module listed are ever served. A request names an asset, an
example or a (demo, keyframe id) pair; the path is built from the listing,
never from the request, so no request can reach another file (``..``, an
absolute path, a symlink's target outside the folder are all just names that
are not in the listing).

- Examples: the ``*.json`` files directly under ``GNET_DEMO_EXAMPLES`` (what
  ``gnet export-demo --all`` writes), re-listed when the folder changes.
- Images: ``GNET_DEMO_IMAGES`` laid out as the dataset's ``maniac_keyframes``,
  ``<split>/<ACTION>_SECs/<Demo>/KeyFrame_<id, 6 digits>.png``, indexed by demo
  name once.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field

log = logging.getLogger("gnet.service")

PAGE_DIR = Path(__file__).resolve().parent / "demo_page"
ASSETS = {
    "index.html": "text/html; charset=utf-8",
    "demo.css": "text/css; charset=utf-8",
    "demo.js": "text/javascript; charset=utf-8",
    "page.js": "text/javascript; charset=utf-8",
    "sources.js": "text/javascript; charset=utf-8",
    "controls.js": "text/javascript; charset=utf-8",
    "answers.js": "text/javascript; charset=utf-8",
    "store_view.js": "text/javascript; charset=utf-8",
    "graph.js": "text/javascript; charset=utf-8",
    "validate.js": "text/javascript; charset=utf-8",
}
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
IMAGE = re.compile(r"^KeyFrame_(\d{6})\.png$")


class DemoExample(BaseModel):
    name: str = Field(description="File name without .json, e.g. Chopping_14.")
    keyframes: int
    action: str | None = Field(description="The action the file names (source.action).")
    split: str | None = Field(description="The dataset split it comes from.")


class DemoExamples(BaseModel):
    examples: list[DemoExample] = Field(description="Sorted by name; empty when none are set.")
    images: list[str] = Field(description="Demos whose keyframe images can be shown.")


@dataclass(frozen=True)
class Asset:
    body: bytes
    media_type: str
    etag: str


def _summary(name: str, path: Path) -> DemoExample | None:
    """Name, length and action of one example file; None (logged) when unreadable."""
    try:
        body: Any = json.loads(path.read_bytes())
        keyframes = body["keyframes"]
        source = body.get("source") or {}
        if not isinstance(keyframes, list) or not isinstance(source, dict):
            raise ValueError("keyframes must be a list and source an object")
        action, split = source.get("action"), source.get("split")
        return DemoExample(
            name=name,
            keyframes=len(keyframes),
            action=action if isinstance(action, str) else None,
            split=split if isinstance(split, str) else None,
        )
    except (OSError, ValueError, KeyError, TypeError) as error:
        log.warning("demo example %s skipped: %s", path, error)
        return None


class DemoFiles:
    """The page's assets and the two optional folders (see the module docstring)."""

    def __init__(self, examples: Path | None, images: Path | None) -> None:
        self._examples_dir = examples
        self._images_dir = images
        self._lock = threading.Lock()
        self._assets: dict[str, Asset] = {}
        self._listing: tuple[tuple[tuple[str, int, int], ...], dict[str, DemoExample]] | None = None
        self._example_paths: dict[str, Path] = {}
        self._image_dirs: dict[str, Path] | None = None

    def asset(self, name: str) -> Asset | None:
        """One of the page's own files (read once), or None for any other name."""
        if name not in ASSETS:
            return None
        with self._lock:
            if name not in self._assets:
                body = (PAGE_DIR / name).read_bytes()
                etag = '"' + hashlib.sha256(body).hexdigest()[:20] + '"'
                self._assets[name] = Asset(body, ASSETS[name], etag)
            return self._assets[name]

    def examples(self) -> DemoExamples:
        """The examples folder's JSON files (re-read only when a file changed)."""
        return DemoExamples(
            examples=list(self._list_examples().values()), images=self.image_demos()
        )

    def example(self, name: str) -> bytes | None:
        """The bytes of a listed example, or None when ``name`` is not listed."""
        listed = self._list_examples()
        if name not in listed:
            return None
        try:
            return self._example_paths[name].read_bytes()
        except OSError:
            return None

    def image_demos(self) -> list[str]:
        return sorted(self._index_images())

    def image(self, demo: str, keyframe_id: int) -> Path | None:
        """The PNG of a keyframe of a listed demo, or None."""
        folder = self._index_images().get(demo)
        if folder is None or not 0 <= keyframe_id <= 999_999:
            return None
        path = folder / f"KeyFrame_{keyframe_id:06d}.png"
        return path if path.is_file() else None

    def _list_examples(self) -> dict[str, DemoExample]:
        if self._examples_dir is None:
            return {}
        files = []
        try:
            for path in self._examples_dir.iterdir():
                name = path.name.removesuffix(".json")
                # dataset.json declares a folder dataset's vocabulary: not an example
                example = path.suffix == ".json" and name != "dataset"
                if example and NAME.match(name) and path.is_file():
                    stat = path.stat()
                    files.append((name, stat.st_mtime_ns, stat.st_size))
        except OSError as error:
            log.warning("demo examples folder %s unreadable: %s", self._examples_dir, error)
            return {}
        key = tuple(sorted(files))
        with self._lock:
            if self._listing is not None and self._listing[0] == key:
                return self._listing[1]
        listed: dict[str, DemoExample] = {}
        paths: dict[str, Path] = {}
        for name, _, _ in key:
            path = self._examples_dir / f"{name}.json"
            summary = _summary(name, path)
            if summary is not None:
                listed[name], paths[name] = summary, path
        with self._lock:
            self._listing, self._example_paths = (key, listed), paths
        return listed

    def _index_images(self) -> dict[str, Path]:
        if self._images_dir is None:
            return {}
        with self._lock:
            if self._image_dirs is not None:
                return self._image_dirs
        found: dict[str, Path] = {}
        for folder in sorted(self._images_dir.glob("*/*_SECs/*")):
            if folder.is_dir() and NAME.match(folder.name):
                found.setdefault(folder.name, folder)
        with self._lock:
            self._image_dirs = found
        return found
