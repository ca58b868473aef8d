"""The benchmarks' one way to report: print the figures as JSON, and write them atomically."""

from __future__ import annotations

import json
import os


def emit(res: dict, path: str | None = None) -> None:
    """Print ``res`` as JSON; with ``path``, also write it there (a temporary file, then a rename)."""
    print(json.dumps(res, indent=1))
    if path:
        with open(path + ".tmp", "w") as f:
            json.dump(res, f, indent=1)
        os.replace(path + ".tmp", path)
