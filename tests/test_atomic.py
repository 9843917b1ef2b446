"""Atomic outputs: a failure never leaves a half-written file or a mismatched pair."""

import os

import pytest

from envydepth_usd import atomic
from envydepth_usd.errors import InputError


def test_atomic_path_replaces_only_on_success(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic.atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    with atomic.atomic_path(target) as tmp:
        tmp.write_text("new")
    assert target.read_text() == "new"


def test_new_files_get_ordinary_permissions(tmp_path):
    target = tmp_path / "b.txt"
    atomic.atomic_write_text(target, "x")
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_a_failed_second_rename_puts_the_first_file_back(tmp_path, monkeypatch):
    a, b = tmp_path / "s_residual.exr", tmp_path / "s.usda"
    a.write_text("old residual")
    b.write_text("old stage")
    real_replace = os.replace

    def failing_replace(src, dst):
        if str(dst) == str(b) and ".tmp" in str(src):     # the new stage's rename only
            raise OSError("disk full")
        return real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        with atomic.atomic_paths(a, b) as (ta, tb):
            ta.write_text("new residual")
            tb.write_text("new stage")
    assert a.read_text() == "old residual" and b.read_text() == "old stage"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.usda", "s_residual.exr"]


def test_missing_folder_is_named(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        atomic.atomic_write_text(tmp_path / "nope" / "x.txt", "x")
