"""Atomic outputs: a failure or a kill never leaves a half-written file, a
missing one or a stage beside the wrong residual, and leftovers of a killed
run are removed by the next one."""

import json
import os
import pickle
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from envydepth_usd import atomic
from envydepth_usd.errors import InputError

REPO_ROOT = Path(__file__).resolve().parent.parent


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
        assert atomic.is_temp_name(tmp.name) and tmp.suffix == ".txt"
        tmp.write_text("new")
    assert target.read_text() == "new"


def test_new_files_get_ordinary_permissions(tmp_path):
    target = tmp_path / "b.txt"
    atomic.atomic_write_text(target, "x")
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask
    target.chmod(0o640)                  # a replaced file keeps its permissions
    atomic.atomic_write_text(target, "y")
    assert target.stat().st_mode & 0o777 == 0o640


def test_missing_folder_is_named(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        atomic.atomic_write_text(tmp_path / "nope" / "x.txt", "x")


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_stale_temps_of_dead_writers_are_removed(tmp_path):
    dead = _dead_pid()
    stale = tmp_path / f".s.usdc.edtmp-{dead}-0123abcd.usdc"
    live = tmp_path / f".s.usdc.edtmp-{os.getppid()}-0123abcd.usdc"   # a running process
    other = [tmp_path / ".s.usdc.edtmp-x-0123abcd.usdc", tmp_path / "s.usdc",
             tmp_path / f"notes.edtmp-{dead}-0123abcd.txt"]
    for p in (stale, live, *other):
        p.write_text("x")
    assert atomic.remove_stale_temps(tmp_path) == [stale]
    assert not stale.exists() and live.exists() and all(p.exists() for p in other)
    # and every atomic write removes them
    stale.write_text("x")
    atomic.atomic_write_text(tmp_path / "t.txt", "y")
    assert not stale.exists()


def test_unwritable_folder_is_refused_up_front(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(InputError, match=r"cannot write .*ro: permission denied"):
            atomic.check_writable(folder / "s.usda")
    finally:
        folder.chmod(0o755)


# --------------------------------------------------------------------------
# killing the writer at every step

def _recons(tmp_path):
    """An old and a new reconstruction of a tiny box room whose residuals
    differ (the new one has no lamp layer), with the probe and the
    annotation document on disk."""
    from envydepth_usd.annotations import parse_annotations
    from envydepth_usd.imagefile import write_exr
    from envydepth_usd.pipeline import extract
    from envydepth_usd.probe import probe_from_array
    from envydepth_usd.synthetic import box_room, room_annotation

    room = box_room()
    radiance = room.render(32, 64)[0]
    write_exr(tmp_path / "probe.exr", radiance)
    doc = room_annotation(room, probe="probe.exr", window_distance=3.0)
    (tmp_path / "ann.json").write_text(json.dumps(doc))
    out = []
    for d in (doc, {**doc, "layers": [l for l in doc["layers"] if l["name"] != "lamp"]}):
        ann = parse_annotations(d, source=tmp_path / "ann.json")
        out.append(extract(ann, probe=probe_from_array(radiance, path=tmp_path / "probe.exr")))
    assert not np.array_equal(out[0].residual, out[1].residual)
    return out


DRIVER = textwrap.dedent("""
    import json, os, pickle, signal, sys, threading, time
    import envydepth_usd.usd as u
    from envydepth_usd.usd import author
    new, emissive = pickle.loads(open(sys.argv[1], "rb").read())
    cases = json.loads(sys.argv[2])
    results = []
    for case in cases:
        pid = os.fork()
        if pid == 0:
            op, n, when, delay = case["op"], case["n"], case["when"], case["delay"]
            count = [0]
            def hook(real):
                def f(*a, **k):
                    count[0] += 1
                    if when == "before" and count[0] == n:
                        os.kill(os.getpid(), signal.SIGKILL)
                    r = real(*a, **k)
                    if when == "after" and count[0] == n:
                        os.kill(os.getpid(), signal.SIGKILL)
                    return r
                return f
            if op:
                setattr(os, op, hook(getattr(os, op)))
            if delay is not None:
                t = threading.Timer(delay, lambda: os.kill(os.getpid(), signal.SIGKILL))
                t.daemon = True
                t.start()
            author.write_stage_files(new, os.path.join(case["dir"], "s.usdc"), lights=8,
                                     emissive=emissive)
            os._exit(0)
        _, status = os.waitpid(pid, 0)
        results.append(os.WIFSIGNALED(status))
    print(json.dumps(results))
""")


def _state(folder: Path):
    """(stage bytes, ((name, bytes) of every texture it refers to, ...)) of a
    folder's s.usdc: the residual and the emissive representation's."""
    from pxr import Sdf

    from envydepth_usd.usd.residual import referenced_assets
    stage = folder / "s.usdc"
    names = sorted(referenced_assets(Sdf.Layer.OpenAsAnonymous(str(stage))))
    return stage.read_bytes(), tuple((n, (folder / n).read_bytes()) for n in names)


def _file_operations(write) -> dict:
    """How many times ``write()`` calls each file operation the kill test cuts."""
    counts = {op: 0 for op in ("replace", "unlink", "chmod", "fsync")}
    real = {op: getattr(os, op) for op in counts}

    def counting(op):
        def f(*a, **k):
            counts[op] += 1
            return real[op](*a, **k)
        return f
    try:
        for op in counts:
            setattr(os, op, counting(op))
        write()
    finally:
        for op, f in real.items():
            setattr(os, op, f)
    return counts


def test_a_kill_at_any_step_leaves_the_old_pair_or_the_new(tmp_path):
    import shutil

    from handmade_emissive import handmade_emissive

    from envydepth_usd.imagefile import read_image
    from envydepth_usd.usd import read_stage, write_stage

    old, new = _recons(tmp_path)
    emissive = {id(old): handmade_emissive(old), id(new): handmade_emissive(new)}

    def write(recon, path):
        return write_stage(recon, path, lights=8, emissive=emissive[id(recon)])
    base = tmp_path / "base"
    base.mkdir()
    for name in ("probe.exr", "ann.json"):
        shutil.copy(tmp_path / name, base / name)
    write(old, base / "s.usdc")                        # few lights: a fast write
    old_state = _state(base)
    assert len(old_state[1]) > 3                       # the residual and the emissive textures
    inputs = {n: (base / n).read_bytes() for n in ("probe.exr", "ann.json")}

    # Every call of the file operations the writer makes (each texture's
    # and the stage's), killed just before it and just after it; then kills
    # at moments spread over the write (inside the USD export, the EXR
    # write, ...).
    (tmp_path / "timing").mkdir()
    t0 = time.perf_counter()
    write(new, tmp_path / "timing" / "s.usdc")
    duration = time.perf_counter() - t0
    shutil.rmtree(tmp_path / "timing")
    shutil.copytree(base, tmp_path / "timing")
    counts = _file_operations(lambda: write(new, tmp_path / "timing" / "s.usdc"))
    assert counts["replace"] >= 3, counts          # residual, filled dome (new), the commit
    cases = [{"op": op, "n": n, "when": when, "delay": None}
             for op, count in counts.items()
             for n in range(1, max(count, 2) + 1) for when in ("before", "after")]
    cases += [{"op": None, "n": 0, "when": "", "delay": duration * f}
              for f in (0.05, 0.2, 0.4, 0.6, 0.8, 0.95)]
    for i, c in enumerate(cases):
        c["dir"] = str(tmp_path / f"case{i}")
        shutil.copytree(base, c["dir"])
    (tmp_path / "new.pkl").write_bytes(pickle.dumps((new, emissive[id(new)])))
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", DRIVER, str(tmp_path / "new.pkl"),
                        json.dumps(cases)], cwd=REPO_ROOT, capture_output=True, text=True,
                       timeout=600, env=env)
    assert p.returncode == 0, p.stderr
    killed = json.loads(p.stdout.strip().splitlines()[-1])
    assert sum(killed) >= len(cases) // 2, killed     # most cases really were cut short

    saw = {"old": 0, "new": 0}
    for c, _was_killed in zip(cases, killed):
        folder = Path(c["dir"])
        for name, data in inputs.items():
            assert (folder / name).read_bytes() == data, (c, name)
        state = _state(folder)                 # the stage and its residual both exist
        if state == old_state:
            saw["old"] += 1
        else:
            saw["new"] += 1
            contents = read_stage(folder / "s.usdc")
            assert list(contents.layers) == [l.name for l in new.local_layers], c
            img, _ = read_image(contents.residual_path)
            np.testing.assert_array_equal(img, new.residual)
            img, _ = read_image(contents.filled_path)
            np.testing.assert_array_equal(img, emissive[id(new)].dome)
        # the next run cleans up: no temp file, no unreferenced texture
        write(new, folder / "s.usdc")
        names = sorted(p.name for p in folder.iterdir())
        assert not [n for n in names if atomic.TEMP_MARK in n], (c, names)
        textures = [n for n, _ in _state(folder)[1]]
        assert names == sorted(["ann.json", "probe.exr", "s.usdc", *textures]), (c, names)
    assert saw["old"] and saw["new"], saw


# --------------------------------------------------------------------------
# SIGTERM is Ctrl+C

SIGTERM_DRIVER = textwrap.dedent("""
    import os, signal, sys
    from envydepth_usd import atomic, cli
    from envydepth_usd.usd import author
    where = sys.argv[1]
    if where == "export":
        real = author._export_layer
        def export(*a, **k):
            real(*a, **k)                      # the temporary stage is complete
            os.kill(os.getpid(), signal.SIGTERM)
        author._export_layer = export
    else:                                      # inside the commit
        real_replace = atomic.replace
        def replace(tmp, target):
            if str(target).endswith(".usda"):
                os.kill(os.getpid(), signal.SIGTERM)
            real_replace(tmp, target)
        atomic.replace = replace
    sys.exit(cli.main(sys.argv[2:]))
""")


@pytest.mark.parametrize("where", ["export", "commit"])
def test_sigterm_is_handled_like_ctrl_c(tmp_path, where):
    from envydepth_usd.synthetic import box_room, room_annotation
    from envydepth_usd.imagefile import write_exr

    room = box_room()
    write_exr(tmp_path / "probe.exr", room.render(32, 64)[0])
    doc = room_annotation(room, probe="probe.exr", window_distance=3.0)
    (tmp_path / "ann.json").write_text(json.dumps(doc))
    argv = ["-q", "extract", str(tmp_path / "ann.json"), "-o", str(tmp_path / "s.usda"),
            "--lights", "8"]
    from envydepth_usd.cli import main
    assert main(argv) == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    doc["layers"] = [l for l in doc["layers"] if l["name"] != "lamp"]
    (tmp_path / "ann.json").write_text(json.dumps(doc))
    before["ann.json"] = (tmp_path / "ann.json").read_bytes()
    p = subprocess.run([sys.executable, "-c", SIGTERM_DRIVER, where, *argv], cwd=REPO_ROOT,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 130, p.stderr
    assert "Traceback" not in p.stderr
    after = {q.name: q.read_bytes() for q in tmp_path.iterdir()}
    assert not [n for n in after if atomic.TEMP_MARK in n], sorted(after)
    if where == "export":
        assert p.stderr.strip() == "interrupted; nothing was overwritten"
        assert after == before
    else:                                    # the commit is never cut in two
        assert p.stderr.strip() == "interrupted after the stage was written in full"
        assert after["s.usda"] != before["s.usda"]
        assert len([n for n in after if n.startswith("s_residual.")]) == 1
        assert _pair_ok(tmp_path / "s.usda")


def _pair_ok(stage: Path) -> bool:
    from envydepth_usd.usd import read_stage
    return read_stage(stage).residual_path.is_file()
