"""Print the requirements of pyproject.toml's core and the given extras, one a line.

Both images install their dependencies from this before copying the sources,
so the layer cache survives a source change and the pins are pyproject's.
Usage: ``python docker/requirements.py serve > requirements.txt``.
"""

import sys
import tomllib

with open("pyproject.toml", "rb") as file:
    project = tomllib.load(file)["project"]
extras = project["optional-dependencies"]
unknown = [name for name in sys.argv[1:] if name not in extras]
if unknown:
    sys.exit(f"unknown extra(s) {unknown}; pyproject.toml has {sorted(extras)}")
print("\n".join(project["dependencies"] + [r for name in sys.argv[1:] for r in extras[name]]))
