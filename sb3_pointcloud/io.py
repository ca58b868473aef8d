"""Files written whole or not at all."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager


def atomic_write(path: str, write: Callable, binary: bool = False) -> None:
    """``write(f)`` into a temporary file beside ``path``, fsynced, then renamed into place: a
    reader (or a crash, or a full disk) never sees a half-written file, only the old one or the new."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def atomic_write_bytes(path: str, data: bytes) -> None:
    """``data`` into ``path`` whole or not at all (:func:`atomic_write` in binary mode)."""
    atomic_write(path, lambda f: f.write(data), binary=True)


@contextmanager
def staged_folder(path: str) -> Iterator[str]:
    """A new folder beside ``path`` to write a result set into; on success it replaces ``path`` (the
    old one, if any, moved aside and then removed), on failure it is removed and ``path`` is left as
    it was. So a reader never meets new files beside old ones, even after a full disk."""
    path = os.path.normpath(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{path!r} is a file, not a results folder: it is left as it is")
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    stage = tempfile.mkdtemp(dir=parent, prefix=f".{os.path.basename(path)}.tmp-")
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    old = None
    if os.path.exists(path):
        old = os.path.join(parent, f".{os.path.basename(path)}.old-{time.time_ns()}")
        os.replace(path, old)
    os.replace(stage, path)
    if old:
        shutil.rmtree(old, ignore_errors=True)
