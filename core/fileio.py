"""Atomic output: write to a temporary file beside the target, then ``os.replace``.

A reader never sees a half-written file, and a failure leaves any previous file intact.
The files and folders get the permissions a plain ``open`` / ``mkdir`` would give them
(the user's umask; an overwritten file keeps its own), not ``tempfile``'s owner-only ones:
a studio's take folders are read by other people and machines.
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import uuid
from collections.abc import Iterator
from typing import Any

from .errors import MocapInputError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[str]:
    """Yield a temporary path in the target's directory; on success it replaces ``path``.

    Use for writers that want a file name (OpenCV, Blender).  On an exception the
    temporary file is removed and ``path`` is untouched.
    """
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    base, ext = os.path.splitext(os.path.basename(path))
    tmp = _new_file(d, "." + base + ".", ".part" + ext)
    try:
        yield tmp
        if os.path.exists(path):
            shutil.copymode(path, tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def _new_file(d, prefix, suffix):
    """Create an empty file of a new name in ``d`` with the umask's permissions (as
    ``open(..., "w")`` would; ``tempfile.mkstemp`` gives 0600); returns its path."""
    for _ in range(100):
        p = os.path.join(d, f"{prefix}{uuid.uuid4().hex[:10]}{suffix}")
        try:
            fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return p
    raise FileExistsError(f"no free temporary name in {d}")


def make_temp_dir(parent: str | os.PathLike, prefix: str) -> str:
    """A new folder in ``parent`` with the umask's permissions (as ``os.mkdir`` would;
    ``tempfile.mkdtemp`` gives 0700), for outputs put in place later by
    :func:`commit_folder`; returns its path."""
    os.makedirs(parent, exist_ok=True)
    for _ in range(100):
        p = os.path.join(parent, f"{prefix}{uuid.uuid4().hex[:10]}")
        try:
            os.mkdir(p, 0o777)
        except FileExistsError:
            continue
        return p
    raise FileExistsError(f"no free temporary folder name in {parent}")


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding=encoding, newline="\n") as f:
            f.write(text)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def read_json(path: str | os.PathLike, what: str = "file") -> Any:
    """Parse a JSON file; a missing, unreadable or malformed file raises MocapInputError
    naming ``what`` and the path."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except OSError as e:
        raise MocapInputError(f"cannot read {what} {path}: {e.strerror}") from e
    except json.JSONDecodeError as e:
        raise MocapInputError(f"{what} {path} is not valid JSON: {e}") from e


def commit_folder(tmp: str | os.PathLike, out: str | os.PathLike) -> None:
    """Put the finished folder ``tmp`` in place of ``out``: a rename when ``out`` does not
    exist; else ``out`` is renamed aside first and removed after (a reader sees the old
    folder, no folder, or the new one: never a mix)."""
    old = None
    if os.path.lexists(out):
        old = os.path.join(os.path.dirname(out), f".{os.path.basename(out)}.old-{uuid.uuid4().hex[:8]}")
        os.rename(out, old)
    try:
        os.rename(tmp, out)
    except OSError:
        if old is not None and not os.path.lexists(out):
            os.rename(old, out)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
