"""The wheel, installed outside the checkout, is the whole product.

The wheel is built from this tree (a copy of its tracked and unignored
files, so stale ``build/`` output cannot leak in) without build isolation,
installed with ``--no-deps`` into a fresh virtual environment, and its
``envydepth`` console script is run from a folder outside the repository
with no ``PYTHONPATH``: ``extract``, ``info``, ``export-vpls``, ``preview``,
``demo`` for both bundled samples, ``gui`` offscreen and ``usdview``. Every
file the commands need (the schema's plugInfo.json, the samples, the
usdview plugin) must therefore come from the installed package.

The dependencies (numpy, scipy, numba, usd-core, OpenImageIO, PySide6:
about 1.5 GB) are not reinstalled into the new environment for every run,
which is neither affordable nor possible offline: a ``.pth`` file there
names this interpreter's site-packages. Python only appends a directory
named in a ``.pth`` to ``sys.path``; it does not process the ``.pth`` files
inside it, so the editable install's finder (which would map
``envydepth_usd`` onto the checkout) is not loaded. That the package comes
from the new environment is asserted anyway.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import site
import subprocess
import sys
import venv
import zipfile
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

from envydepth_usd.vplfile import parse_vpls

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_stages"
TIMEOUT = 600


def _source_files() -> list[str]:
    """The tree's files as a fresh clone plus uncommitted work would have them."""
    try:
        out = subprocess.run(["git", "-C", str(REPO), "ls-files", "-z", "--cached", "--others",
                              "--exclude-standard"], capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        pytest.fail(f"the wheel is built from the git tree's files; git ls-files failed: {e}")
    return sorted(f for f in out.decode().split("\0") if f and (REPO / f).is_file())


def _run(args, cwd, env, ok=True):
    p = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True,
                       text=True, timeout=TIMEOUT)
    if ok:
        assert p.returncode == 0, f"{args}: exit {p.returncode}\n{p.stdout}\n{p.stderr}"
    assert "Traceback" not in p.stderr, p.stderr
    return p


class Installed:
    """The wheel, the environment it is installed in, and a user's folder."""

    def __init__(self, root: Path):
        self.root = root
        self.files = _source_files()
        src = root / "src"
        for f in self.files:
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / f, src / f)
        dist = root / "dist"
        # no isolation and no index: only what `make setup` installed is used
        self.build = _run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                           "--no-build-isolation", "--no-index", "-w", dist, src],
                          root, dict(os.environ))
        (self.wheel,) = dist.glob("envydepth_usd-*.whl")
        self.venv = root / "venv"
        venv.EnvBuilder(with_pip=False, symlinks=True).create(self.venv)
        self.python = self.venv / "bin" / "python"
        self.exe = self.venv / "bin" / "envydepth"
        _run([sys.executable, "-m", "pip", "--python", self.python, "install", "--no-deps",
              "--no-index", "--no-compile", self.wheel], root, dict(os.environ))
        purelib = _run([self.python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                       root, dict(os.environ)).stdout.strip()
        self.site = Path(purelib)
        deps = [p for p in site.getsitepackages() if Path(p).is_dir()]
        (self.site / "_envydepth_test_dependencies.pth").write_text("\n".join(deps) + "\n")
        self.home = root / "user"          # a user's folder, outside the repository
        self.home.mkdir()
        self.env = {k: v for k, v in os.environ.items()
                    if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV")}
        self.env["PATH"] = os.pathsep.join([str(self.venv / "bin"), os.defpath])
        self.env["QT_QPA_PLATFORM"] = "offscreen"

    def envydepth(self, *args, ok=True, env=None):
        return _run([self.exe, *args], self.home, env or self.env, ok=ok)

    def python_c(self, code, *args):
        return _run([self.python, "-c", code, *args], self.home, self.env)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    have = tuple(int(x) for x in version("setuptools").split(".")[:2])
    if have < (77, 0):
        pytest.fail(f"building the wheel needs setuptools >= 77 (found {version('setuptools')}); "
                    "run `make setup` (the dev extra installs it)")
    inst = Installed(tmp_path_factory.mktemp("wheel"))
    assert REPO not in inst.home.resolve().parents
    return inst


def test_the_wheel_builds_without_warnings_and_holds_the_tree(installed):
    log = installed.build.stdout + installed.build.stderr
    assert not re.search(r"warning|deprecat", log, re.IGNORECASE), log
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    # every module of the two packages, at the same place
    code = [f for f in installed.files
            if f.endswith(".py") and f.split("/")[0] in ("envydepth_usd", "usdview_plugin")]
    assert len(code) > 30
    assert sorted(set(code) - names) == []
    # the schema and the samples (make_samples.py is a script, not data)
    data = {f: "envydepth_usd/schemas/" + f[len("schemas/"):] for f in installed.files
            if f.startswith("schemas/")}
    data.update({f: "envydepth_usd/samples/" + f[len("sample_stages/"):]
                 for f in installed.files if f.startswith("sample_stages/")})
    assert {"schemas/plugInfo.json", "schemas/generatedSchema.usda", "schemas/schema.usda",
            "sample_stages/room/room.json", "sample_stages/courtyard/courtyard.exr",
            "sample_stages/courtyard/LICENSE.txt", "sample_stages/city/city.json",
            "sample_stages/city/city.exr", "sample_stages/city/LICENSE.txt"} <= set(data)
    assert sorted(set(data.values()) - names) == []
    for extra in ("envydepth_usd/py.typed", "usdview_plugin/plugInfo.json"):
        assert extra in names
    dist_info = "envydepth_usd-0.1.0.dist-info/"
    assert dist_info + "licenses/LICENSE" in names
    # only the product: no tests, benchmarks, scripts, top-level data folders
    tops = {n.split("/")[0] for n in names}
    assert tops == {"envydepth_usd", "usdview_plugin", dist_info.rstrip("/")}
    meta = zipfile.ZipFile(installed.wheel).read(dist_info + "METADATA").decode()
    assert "License-Expression: Apache-2.0 AND CC0-1.0" in meta.splitlines()
    assert "Apache License" in (REPO / "LICENSE").read_text()[:200]


def test_the_installed_package_is_imported_not_the_checkout(installed):
    code = ("import json, sys, envydepth_usd, usdview_plugin\n"
            "from envydepth_usd import resources, usd\n"
            "from pxr import Plug\n"
            "print(json.dumps({'pkg': envydepth_usd.__file__, 'plugin': usdview_plugin.__file__,\n"
            "  'schemas': str(resources.schema_dir()), 'plugin_dir': str(resources.usdview_plugin_dir()),\n"
            "  'sample': str(resources.sample_annotations('courtyard')),\n"
            "  'registered': Plug.Registry().GetPluginWithName('envyDepthUsd').path,\n"
            "  'schema_available': usd.schema_available(),\n"
            "  'editable': [m for m in sys.modules if 'editable' in m]}))\n")
    got = json.loads(installed.python_c(code).stdout)
    site_pkg = installed.site.resolve()
    for key in ("pkg", "plugin", "schemas", "plugin_dir", "sample", "registered"):
        assert site_pkg in Path(got[key]).resolve().parents, (key, got[key])
    assert Path(got["registered"]).resolve() == site_pkg / "envydepth_usd" / "schemas"
    assert got["schema_available"] is True and got["editable"] == []
    assert (site_pkg / "envydepth_usd" / "py.typed").is_file()


def test_extract_info_export_and_preview_from_the_installed_script(installed, tmp_path):
    import OpenImageIO as oiio

    from envydepth_usd import usd

    home = installed.home
    for name in ("room_256.json", "room_256.exr"):
        shutil.copy(SAMPLES / "room" / name, home / name)
    names = [layer["name"] for layer in json.loads((home / "room_256.json").read_text())["layers"]]
    p = installed.envydepth("-q", "extract", "room_256.json", "-o", "room.usdc")
    assert (home / "room.usdc").is_file()
    assert len(list(home.glob("room_residual.*.exr"))) == 1     # its name carries a content hash
    (summary,) = p.stdout.splitlines()
    per_layer = dict(re.findall(r"(\w+): \d+ px \((\d+) VPLs\)", summary))
    assert list(per_layer) == names
    total = int(re.search(r"\| (\d+) VPLs", summary).group(1))
    assert total == sum(map(int, per_layer.values())) > 0

    # info: every layer with the VPL count the extraction reported
    p = installed.envydepth("info", "room.usdc")
    assert f"local layers: {len(names)}" in p.stdout
    for name, n in per_layer.items():
        assert re.search(rf"^    {name} \[.*\n      pixels \d+, VPLs {n},", p.stdout, re.M), name
    # the schema is known in the installed package's process: its plugInfo.json was found
    code = ("import sys\nfrom envydepth_usd import usd\nfrom pxr import Usd\n"
            "s = Usd.Stage.Open(sys.argv[1])\n"
            "layers = [p for p in s.Traverse() if 'EnvyDepthLayerAPI' in p.GetAppliedSchemas()]\n"
            "print(len(layers), all(p.HasAPI('EnvyDepthLayerAPI') for p in layers))\n")
    assert installed.python_c(code, home / "room.usdc").stdout.split() == [str(len(names)), "True"]

    # export-vpls: the stage's VPLs (read here, by the checkout's reader), in order
    p = installed.envydepth("export-vpls", "room.usdc", "-o", "vpls.txt")
    assert p.stdout.strip() == f"wrote {total} VPLs from {len(names)} layers to vpls.txt"
    exported = parse_vpls((home / "vpls.txt").read_text())
    sets = [v for v in usd.read_stage(home / "room.usdc").layers.values() if len(v)]
    np.testing.assert_allclose(exported["positions"], np.concatenate([v.positions for v in sets]),
                               rtol=1e-5, atol=1e-6)

    # preview: three 64x40 panels (IBL, lights, emissive), 4 px gaps, a 22 px label band
    p = installed.envydepth("preview", "room.usdc", "-o", "compare.png", "--width", "64",
                            "--height", "40", "--lights", "32")
    inp = oiio.ImageInput.open(str(home / "compare.png"))
    assert inp is not None, oiio.geterror()
    assert (inp.spec().width, inp.spec().height) == (3 * 64 + 2 * 4, 40 + 22)
    inp.close()


def test_demo_runs_both_bundled_samples(installed):
    import OpenImageIO as oiio

    # The two at once (two cores); the contact sheet, two thirds of a demo's
    # time, for the room only (tests/test_preview.py checks what it shows).
    args = {"room": [], "courtyard": ["--no-preview"]}
    runs = {s: subprocess.Popen([str(installed.exe), "-q", "demo", "--sample", s,
                                 "-o", f"demo-{s}", *extra],
                                cwd=installed.home, env=installed.env, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            for s, extra in args.items()}
    for sample, proc in runs.items():
        out, err = proc.communicate(timeout=TIMEOUT)
        assert proc.returncode == 0, f"{sample}: {out}\n{err}"
        assert "Traceback" not in err and "error:" not in err, err
        summary, wrote = out.splitlines()
        doc = json.loads((SAMPLES / sample / f"{sample}.json").read_text())
        assert re.findall(r"(?:^|; )([\w ]+): \d+ px", summary) == [layer["name"] for layer in doc["layers"]]
        assert int(re.search(r"\| (\d+) VPLs", summary).group(1)) > 0
        folder = installed.home / f"demo-{sample}"
        (residual,) = folder.glob(f"{sample}_residual.*.exr")     # named by a content hash
        files = [f"{sample}.usdc", residual.name, f"{sample}_selections.png",
                 f"{sample}_distance.png"]
        for name in files:
            assert (folder / name).is_file() and name in wrote, name
        for name in files[2:]:           # the probe's size: both samples are 1024x512
            inp = oiio.ImageInput.open(str(folder / name))
            assert inp is not None, oiio.geterror()
            assert (inp.spec().width, inp.spec().height) == (1024, 512), name
            assert inp.spec().nchannels in (3, 4)
            inp.close()
        preview = f"{sample}_preview.png"
        assert (folder / preview).is_file() == (preview in wrote) == (sample == "room")


def test_gui_starts_offscreen_and_usdview_says_it_is_missing(installed):
    doc = installed.home / "gui.json"
    shutil.copy(SAMPLES / "room" / "room_256.json", doc)
    shutil.copy(SAMPLES / "room" / "room_256.exr", installed.home / "room_256.exr")
    before = sorted(f.name for f in installed.home.iterdir())
    p = installed.envydepth("gui", "--quit-when-ready", doc.name)
    assert sorted(f.name for f in installed.home.iterdir()) == before    # no autosave
    (line,) = p.stdout.splitlines()
    names = [layer["name"] for layer in json.loads(doc.read_text())["layers"]]
    assert line.startswith("gui ready: EnvyDepth — gui.json | layers: " + ", ".join(names) + " |")
    assert int(re.search(r"3D preview: (\d+) points", line).group(1)) > 0

    # no usdview on PATH (usd-core has none): a one-line error, exit status 2
    env = dict(installed.env, PATH=str(installed.venv / "bin"))
    stage = installed.site / "envydepth_usd" / "samples" / "room" / "room_256.usdc"
    assert stage.is_file()
    p = installed.envydepth("usdview", stage, ok=False, env=env)
    assert p.returncode == 2, p.stderr
    assert p.stderr.startswith("error: envydepth usdview: usdview is not installed")
    assert len(p.stderr.strip().splitlines()) == 1
    # for a usdview started by hand: the installed package's folders
    script = ('eval "$(envydepth usdview --print-env)" && '
              'printf "%s\\n" "$PXR_PLUGINPATH_NAME" "$PYTHONPATH"')
    p = _run(["sh", "-c", script], installed.home, dict(installed.env, PXR_PLUGINPATH_NAME="/x"))
    site_pkg = installed.site.resolve()
    assert p.stdout.splitlines() == [
        os.pathsep.join([str(site_pkg / "usdview_plugin"), str(site_pkg / "envydepth_usd" / "schemas"),
                         "/x"]),
        str(site_pkg)]
