"""Where the project keeps what it builds for the user: one rule for every cache folder."""

from __future__ import annotations

import os
from pathlib import Path


def cache_folder(env: str, name: str) -> Path:
    """``$env`` if set, else ``${XDG_CACHE_HOME:-~/.cache}/backhoe-cosim/<name>``."""
    value = os.environ.get(env)
    if value:
        return Path(value).expanduser()
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "backhoe-cosim" / name
