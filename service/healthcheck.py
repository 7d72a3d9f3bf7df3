"""``python -m service.healthcheck``: exit 0 when the local service is ready.

The container's ``HEALTHCHECK`` (and compose's) runs this. It reads the same
settings as ``gnet serve`` so that it asks the address the server really
listens on: a wildcard bind (``0.0.0.0``, ``::``) is asked on loopback. It uses
the standard library only and never imports the app, so a check costs a few
tens of milliseconds, not a model load.
"""

from __future__ import annotations

import json
import sys
import urllib.error
import urllib.request

from service.settings import Settings

WILDCARDS = {"0.0.0.0": "127.0.0.1", "::": "::1", "": "127.0.0.1"}


def readyz_url(settings: Settings) -> str:
    host = WILDCARDS.get(settings.host, settings.host)
    if ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{settings.port}/readyz"


def check(url: str, timeout: float = 2.0) -> tuple[bool, str]:
    """``(ready, what it answered)``."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as response:
            body = json.loads(response.read())
            return True, f"ready, serving {body.get('models')}"
    except urllib.error.HTTPError as error:
        return False, f"{url}: HTTP {error.code} {error.read().decode(errors='replace')[:200]}"
    except (urllib.error.URLError, OSError, ValueError) as error:
        return False, f"{url}: {error}"


def main() -> int:
    ready, message = check(readyz_url(Settings()))
    print(message, file=sys.stdout if ready else sys.stderr)
    return 0 if ready else 1


if __name__ == "__main__":
    sys.exit(main())
