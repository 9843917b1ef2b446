"""The stage's textures on their own thread (usd/textures.py): computed and
written while the stage is built, and nothing left behind when the write fails."""

from __future__ import annotations

import threading

import pytest

import envydepth_usd.usd  # noqa: F401  (registers the schema before any stage)
from envydepth_usd import emissive as emissive_pkg
from envydepth_usd.usd import author, read_stage, write_stage
from envydepth_usd.usd.textures import plan_textures
from test_usd_stage import make_recon


def test_the_lights_are_authored_while_the_emissive_representation_is_computed(
        tmp_path, monkeypatch):
    # The representation waits until the lights' reduction has begun: written
    # one after the other, the write would wait for ever (here: 60 s, then fail).
    recon = make_recon(tmp_path)
    lights_begun = threading.Event()
    seen = {}
    real_open, real_representation = author._open_stage, emissive_pkg.emissive_representation

    def open_stage(*a, **k):
        lights_begun.set()
        return real_open(*a, **k)

    def representation(*a, **k):
        seen["thread"] = threading.current_thread()
        seen["overlapped"] = lights_begun.wait(timeout=60)
        return real_representation(*a, **k)

    monkeypatch.setattr(author, "_open_stage", open_stage)
    monkeypatch.setattr(emissive_pkg, "emissive_representation", representation)
    path = write_stage(recon, tmp_path / "room.usdc", lights=8)
    assert seen["overlapped"] and seen["thread"] is not threading.main_thread()
    contents = read_stage(path)
    assert contents.filled_path.is_file()
    # the same textures as planned on one thread
    residual, files = plan_textures(recon, path)
    assert contents.residual_path == residual.path
    assert contents.filled_path == files.dome.path


def test_an_error_on_the_textures_thread_reaches_the_caller_and_nothing_is_left(
        tmp_path, monkeypatch):
    recon = make_recon(tmp_path)
    path = write_stage(recon, tmp_path / "room.usdc", lights=8)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    from envydepth_usd.usd import textures
    real = textures.write_texture
    calls = []

    def failing(p, pixels, colorspace):
        calls.append(p.name)
        if len(calls) == 3:               # the residual and the dome are written by then
            raise OSError(28, "No space left on device")
        real(p, pixels, colorspace)

    monkeypatch.setattr(textures, "write_texture", failing)
    other = make_recon(tmp_path, seed=7)
    with pytest.raises(OSError, match="No space left"):
        write_stage(other, path, lights=8)
    assert len(calls) == 3
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert after == before                 # the old stage, its textures, nothing new


def test_a_failure_while_building_stops_the_textures_and_removes_what_they_wrote(
        tmp_path, monkeypatch):
    recon = make_recon(tmp_path)
    path = write_stage(recon, tmp_path / "room.usdc", lights=8)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    from envydepth_usd.usd import textures
    real = textures.write_texture
    written, first_written = [], threading.Event()

    def slow(p, pixels, colorspace):
        real(p, pixels, colorspace)
        written.append(p.name)
        first_written.set()

    def broken_layer(*a, **k):
        assert first_written.wait(timeout=60)   # a new texture is on disk by now
        raise RuntimeError("authoring failed")

    monkeypatch.setattr(textures, "write_texture", slow)
    monkeypatch.setattr(author, "_author_layer", broken_layer)
    with pytest.raises(RuntimeError, match="authoring failed"):
        write_stage(make_recon(tmp_path, seed=7), path, lights=8)
    assert written and not set(written) & set(before)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert after == before


def test_the_textures_on_the_calling_thread_give_the_same_stage_and_files(tmp_path):
    from pxr import Sdf

    from envydepth_usd.imagefile import read_image
    recon = make_recon(tmp_path)
    out = {}
    for beside in (True, False):
        folder = tmp_path / str(beside)
        folder.mkdir()
        written = author.write_stage_files(recon, folder / "room.usdc", lights=8,
                                           texture_thread=beside)
        out[beside] = (Sdf.Layer.OpenAsAnonymous(str(written.stage)).ExportToString(),
                       [(p.name, read_image(p)[0].tobytes()) for p in
                        (written.residual, *written.textures)])
    assert out[True] == out[False]
    assert len(out[True][1]) > 2
