"""The shipped renderers of ``deploy/`` (``deploy/haproxy/render.py``, ``deploy/nginx/render.py``).

They are scripts, not a package (a deployment runs them with nothing but
Python), so they are loaded by path. ``REPO`` is this checkout: the package
is installed editable (``make install``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[1]


def renderer(proxy: str) -> ModuleType:
    """``deploy/<proxy>/render.py`` as a module (its ``render(bind, servers)``)."""
    spec = importlib.util.spec_from_file_location(
        f"{proxy}_render", REPO / "deploy" / proxy / "render.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
