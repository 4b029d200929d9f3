"""Where the project keeps what it builds for the user: one rule for every cache folder."""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def cache_folder(env: str, name: str) -> Path:
    """``$env`` if set, else ``${XDG_CACHE_HOME:-~/.cache}/backhoe-cosim/<name>``."""
    value = os.environ.get(env)
    if value:
        return Path(value).expanduser()
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "backhoe-cosim" / name


@contextmanager
def folder_lock(folder: Path, name: str = ".lock") -> Iterator[None]:
    """An exclusive lock on ``folder`` (created if missing) through its file ``name``, held for
    the ``with`` block: concurrent processes that build into the same folder take turns."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / name, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
