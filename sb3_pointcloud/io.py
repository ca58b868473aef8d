"""Files written whole or not at all."""

from __future__ import annotations

import os
import shutil
import tempfile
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
def staged_folder(path: str, names: tuple[str, ...]) -> Iterator[str]:
    """A new folder beside ``path`` to write a command's result set into; on success its files
    replace, in ``path``, the files of that set (``names``: the command's outputs; one left from
    an older run but not written now is removed), each renamed into place; every other file and
    folder in ``path`` is left as it is. On failure the stage is removed and ``path`` is untouched.

    :param path: the output folder (made if missing)
    :param names: the file names the command writes
    """
    path = os.path.normpath(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{path!r} is a file, not a results folder: it is left as it is")
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    stage = tempfile.mkdtemp(dir=parent, prefix=f".{os.path.basename(path)}.tmp-")
    try:
        yield stage
        written = set(os.listdir(stage))
        if not written <= set(names):
            raise RuntimeError(f"the stage holds files the command does not declare: {sorted(written - set(names))}")
        os.makedirs(path, exist_ok=True)
        for name in names:
            if name not in written and os.path.isfile(os.path.join(path, name)):
                os.remove(os.path.join(path, name))
        for name in sorted(written):
            os.replace(os.path.join(stage, name), os.path.join(path, name))
    finally:
        shutil.rmtree(stage, ignore_errors=True)
