"""Where the project keeps what it builds for the user: one rule for every cache folder."""

from __future__ import annotations

import fcntl
import os
import shutil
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


KEEP = 20
"""Entries a cache folder keeps (the most recently used): one per version of what it holds
(and per platform and flags for the binaries), so that checkouts of a few versions side by
side each find theirs, while the folder does not grow with every change of the sources."""


def used(entry: Path) -> None:
    """Mark the cache entry (a folder of ``cache_folder``) as just used, for :func:`prune`."""
    try:
        os.utime(entry)
    except OSError:       # a read-only cache: nothing to mark, nothing will be pruned
        pass


def prune(folder: Path, keep: int | None = None) -> list[Path]:
    """Remove the entries (sub-folders) of the cache ``folder`` beyond the ``keep`` (default
    :data:`KEEP`) most recently used (:func:`used`); an entry whose :func:`folder_lock` is
    held (it is being built) is left. Returns the entries removed."""
    keep = KEEP if keep is None else keep
    try:
        entries = sorted((p for p in folder.iterdir() if p.is_dir() and not p.is_symlink()),
                         key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return []
    removed = []
    for entry in entries[keep:]:
        try:
            with open(entry / ".lock", "w") as fh:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                shutil.rmtree(entry)
        except OSError:   # locked, or gone already
            continue
        removed.append(entry)
    return removed
