"""Atomic output: write beside the target, then rename over it.

A failure part-way (an exception, a full disk, a killed process) leaves the
previous file untouched; the temporary file is removed.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from .errors import InputError

__all__ = ["check_output_dir", "atomic_path", "atomic_paths", "atomic_write_text"]


def check_output_dir(path) -> Path:
    """Fail early, with the folder named, when an output's folder is missing."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"output folder {str(parent)!r} does not exist; create it first",
                         str(path))
    return path


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success rename it over
    ``path``, on failure delete it (the one-file case of :func:`atomic_paths`).

    The temporary name keeps the target's extension (writers such as USD and
    OpenImageIO choose the format from it), and the result gets the
    permissions a plain ``open()`` would give (or those of the file it
    replaces), not mkstemp's 0600.
    """
    with atomic_paths(path) as (tmp,):
        yield tmp


def atomic_write_text(path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


@contextlib.contextmanager
def atomic_paths(*paths):
    """Like :func:`atomic_path` for several files that belong together (a
    stage and its residual): yield one temporary path per target; on success
    rename them all, and if a later rename fails, put back the files the
    earlier ones replaced, so the set on disk is either all old or all new."""
    targets = [check_output_dir(p) for p in paths]
    tmps = []
    try:
        for t in targets:
            fd, tmp = tempfile.mkstemp(prefix=f".{t.stem}.", suffix=f".tmp{t.suffix}",
                                       dir=t.parent)
            os.close(fd)
            tmps.append(Path(tmp))
        yield tmps
        umask = os.umask(0)
        os.umask(umask)
        backups = []
        try:
            for t, tmp in zip(targets, tmps):
                mode = (t.stat().st_mode & 0o777) if t.is_file() else (0o666 & ~umask)
                os.chmod(tmp, mode)
                bak = None
                if t.is_file():
                    fd, bak = tempfile.mkstemp(prefix=f".{t.stem}.", suffix=".bak", dir=t.parent)
                    os.close(fd)
                    bak = Path(bak)
                    os.replace(t, bak)
                backups.append((t, bak))
                os.replace(tmp, t)
        except BaseException:
            for t, bak in reversed(backups):
                try:
                    if bak is not None and bak.exists():
                        os.replace(bak, t)
                    elif bak is None and t.exists():
                        t.unlink()
                except OSError:
                    pass        # best effort; the original error is what matters
            raise
        for _, bak in backups:
            if bak is not None and bak.exists():
                bak.unlink()
    finally:
        for tmp in tmps:
            if tmp.exists():
                tmp.unlink()
