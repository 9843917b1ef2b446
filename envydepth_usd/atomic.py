"""Atomic output: write beside the target, then rename over it.

Every file the tool writes is first written in full to a temporary file in
the target's folder and then renamed over the target with one
``os.replace``, which POSIX makes atomic: a reader (or a later run) sees the
old file or the new one, never a mixture. A failure part-way (an exception,
a full disk, Ctrl+C, SIGTERM) leaves the previous file untouched and removes
the temporary file; a killed process (SIGKILL, a power cut) can leave the
temporary file behind, and the next write into that folder removes it
(:func:`remove_stale_temps`).

Temporary files are named ``.<target name>.edtmp-<pid>-<random><suffix>``:
hidden, carrying the target's extension (USD and OpenImageIO choose the
format from it) and the id of the process writing it, so a later run removes
only the leftovers of processes that are gone, never a file another running
writer is still filling.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import signal
import threading
from pathlib import Path

from .errors import InputError

__all__ = ["TEMP_MARK", "check_output_dir", "check_writable", "temp_path_for",
           "is_temp_name", "remove_stale_temps", "atomic_path", "atomic_write_text",
           "replace", "fsync_file", "deferred_signals", "os_error_message"]

#: Marker in the name of every temporary file this tool writes.
TEMP_MARK = ".edtmp-"

_TEMP_RE = re.compile(r"^\..+\.edtmp-(?P<pid>\d+)-[0-9a-f]{8}(?:\.[A-Za-z0-9]+)?$")


def os_error_message(e: OSError) -> str:
    """``read-only file system``: the OS's words for an error, lower case."""
    text = os.strerror(e.errno) if e.errno else (e.strerror or str(e))
    return text[:1].lower() + text[1:]


def check_output_dir(path) -> Path:
    """Fail early, with the folder named, when an output's folder is missing."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"output folder {str(parent)!r} does not exist; create it first",
                         str(path))
    return path


def check_writable(path) -> Path:
    """Fail early when an output cannot be written: its folder is missing,
    is read-only (permissions or a read-only file system), or the target is
    a folder. Creates and removes one temporary file to know for sure.

    Raises
    ------
    InputError
        ``cannot write FOLDER: read-only file system`` and the like.
    """
    path = check_output_dir(path)
    if path.exists() and not path.is_file():
        raise InputError("is a folder (or another non-file) in the way of the output; "
                         "remove it or choose another output path", str(path))
    parent = path.parent if str(path.parent) else Path(".")
    probe = temp_path_for(path)
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise InputError(f"cannot write {parent}: {os_error_message(e)}", str(path)) from None
    return path


def temp_path_for(target) -> Path:
    """A fresh temporary name beside ``target`` (not created)."""
    target = Path(target)
    return target.with_name(f".{target.name}{TEMP_MARK}{os.getpid()}-"
                            f"{secrets.token_hex(4)}{target.suffix}")


def is_temp_name(name: str) -> bool:
    """Whether a file name is one of this tool's temporary names."""
    return _TEMP_RE.match(name) is not None


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:     # someone else's live process
        return True
    except OSError:
        return False
    return True


def remove_stale_temps(folder) -> list[Path]:
    """Remove the temporary files of this tool's naming in ``folder`` whose
    writer process no longer runs (left by a killed run). Files of live
    processes and every other file are left alone; errors are ignored.

    Returns
    -------
    list of Path
        The files removed.
    """
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        m = _TEMP_RE.match(entry.name)
        if m is None or _pid_alive(int(m.group("pid"))):
            continue
        try:
            if entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            pass
    return removed


def fsync_file(path) -> None:
    """Flush a written file to the disk (so a rename after a power cut
    cannot expose an empty file); best effort."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _mode_for(target: Path) -> int:
    """The permissions a plain ``open()`` would give, or those of the file
    being replaced (not mkstemp's 0600)."""
    try:
        return target.stat().st_mode & 0o777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def replace(tmp, target) -> None:
    """Give ``tmp`` the target's permissions, flush it, and rename it over
    ``target`` in one ``os.replace``."""
    tmp, target = Path(tmp), Path(target)
    os.chmod(tmp, _mode_for(target))
    fsync_file(tmp)
    os.replace(tmp, target)


@contextlib.contextmanager
def deferred_signals():
    """Hold SIGINT and SIGTERM back for the duration (main thread only), so
    a commit of several steps is not cut in the middle by Ctrl+C or a
    ``kill``: a signal that arrives meanwhile is recorded, and its handler
    runs when the block ends (raising ``KeyboardInterrupt`` there, for
    Ctrl+C)."""
    if threading.current_thread() is not threading.main_thread():
        yield                       # signals are only handled in the main thread
        return
    caught: list[int] = []

    def record(signum, frame):
        caught.append(signum)

    old = {s: signal.signal(s, record) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        for s in dict.fromkeys(caught):
            handler = old[s]
            if callable(handler):
                handler(s, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), s)


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success rename it over
    ``path``, on failure delete it.

    The temporary name keeps the target's extension, and the result gets the
    permissions a plain ``open()`` would give (or those of the file it
    replaces).
    """
    target = check_output_dir(path)
    remove_stale_temps(target.parent if str(target.parent) else ".")
    tmp = temp_path_for(target)
    try:
        yield tmp
        replace(tmp, target)
    finally:
        with contextlib.suppress(OSError):
            if tmp.exists():
                tmp.unlink()


def atomic_write_text(path, text: str) -> None:
    """Write a text file (UTF-8) atomically; an OS error is an InputError
    naming the folder."""
    try:
        with atomic_path(path) as tmp:
            tmp.write_text(text, encoding="utf-8")
    except OSError as e:
        folder = Path(path).parent
        raise InputError(f"cannot write {folder}: {os_error_message(e)}", str(path)) from None
