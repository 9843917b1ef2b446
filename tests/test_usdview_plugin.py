"""The usdview plugin: discovery through usd-core's real Plug registry, the
container's menus and commands, and the adapter on real stages.

usd-core has no ``pxr.Usdviewq`` (usdview is not on PyPI), so two things
here are stand-ins, named as such: ``StandInPluginContainer`` (a module
installed as ``pxr.Usdviewq.plugin`` in a subprocess, so the real package
can define its container class on it) and :class:`FakeUsdviewApi` and
friends (the few members of usdview's API the plugin uses). Everything
else - Plug, Tf, the stages, the panel, the writer - is real.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from envydepth_usd import synthetic, usd
from envydepth_usd.annotations import Stroke, parse_annotations
from envydepth_usd.errors import InputError
from envydepth_usd.pipeline import extract
from envydepth_usd.probe import write_probe_exr
from envydepth_usd.usd import dome as dome_mod
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

REPO = Path(__file__).resolve().parents[1]
PLUGIN_DIR = REPO / "usdview_plugin"


# ------------------------------------------------------------ discovery

def test_plug_discovers_the_container_and_usdview_could_load_it():
    script = textwrap.dedent(f"""
        import sys, types
        from pxr import Plug, Tf
        reg = Plug.Registry()
        reg.RegisterPlugins({str(PLUGIN_DIR)!r})
        base = Tf.Type.FindByName("pxr.Usdviewq.plugin.PluginContainer")
        derived = [t.typeName for t in base.GetAllDerivedTypes()]
        assert "usdview_plugin.EnvyDepthContainer" in derived, derived
        t = Tf.Type.FindByName("usdview_plugin.EnvyDepthContainer")
        plugin = reg.GetPluginForType(t)
        assert plugin.name == "usdview_plugin" and plugin.isPythonModule
        meta = plugin.metadata["Types"]["usdview_plugin.EnvyDepthContainer"]
        assert meta["bases"] == ["pxr.Usdviewq.plugin.PluginContainer"]
        # Stand-in for usdview's pxr.Usdviewq.plugin (usd-core has none):
        # what usdview's loadPlugins does next is Load() and pythonClass.
        pkg = types.ModuleType("pxr.Usdviewq"); mod = types.ModuleType("pxr.Usdviewq.plugin")
        class PluginContainer:   # StandInPluginContainer
            pass
        PluginContainer.__module__ = "pxr.Usdviewq.plugin"
        mod.PluginContainer = PluginContainer
        pkg.plugin = mod
        sys.modules["pxr.Usdviewq"] = pkg; sys.modules["pxr.Usdviewq.plugin"] = mod
        Tf.Type.Define(PluginContainer)
        plugin.Load()
        cls = t.pythonClass
        import usdview_plugin
        assert cls is usdview_plugin.EnvyDepthContainer, cls
        assert issubclass(cls, PluginContainer)
        inst = cls()
        print("OK", cls.__name__, hasattr(inst, "registerPlugins"), hasattr(inst, "configureView"))
    """)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.strip() == "OK EnvyDepthContainer True True"


def test_importing_the_plugin_needs_no_usdview():
    r = subprocess.run([sys.executable, "-c", "import usdview_plugin, sys; "
                        "print(hasattr(usdview_plugin, 'EnvyDepthContainer'), "
                        "'PySide6' in sys.modules, 'envydepth_usd.ui.panel' in sys.modules)"],
                       capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "False", "False"]      # no Qt until a command runs


# --------------------------------------------------- stand-ins for usdview

class FakeCommandPlugin:
    """Stand-in for usdview's CommandPlugin."""

    def __init__(self, name, display, callback, description):
        self.name, self.displayName, self.callback, self.description = name, display, callback, description

    def run(self, api):
        return self.callback(api)


class FakePlugRegistry:
    """Stand-in for usdview's PluginRegistry (registerCommandPlugin)."""

    def __init__(self):
        self.commands = {}

    def registerCommandPlugin(self, name, displayName, callback, description=""):
        assert name not in self.commands, "usdview aborts all plugins on a duplicate name"
        cmd = FakeCommandPlugin(name, displayName, callback, description)
        self.commands[name] = cmd
        return cmd


class FakeMenu:
    def __init__(self):
        self.items = []

    def addItem(self, cmd, shortcut=None):
        self.items.append(cmd.name)

    def addSeparator(self):
        self.items.append("---")


class FakeUIBuilder:
    """Stand-in for usdview's PluginUIBuilder (findOrCreateMenu)."""

    def __init__(self):
        self.menus = {}

    def findOrCreateMenu(self, name):
        return self.menus.setdefault(name, FakeMenu())


def test_container_registers_the_menu_and_its_commands():
    from usdview_plugin import (COMMAND_ANNOTATE, COMMAND_LIGHT_LIMIT, COMMAND_SHOW, MENU,
                                EnvyDepthPluginLogic)

    logic = EnvyDepthPluginLogic()
    reg, ui = FakePlugRegistry(), FakeUIBuilder()
    api = object()
    logic.registerPlugins(reg, api)
    logic.configureView(reg, ui)
    show = [COMMAND_SHOW["lights"], COMMAND_SHOW["emissive"]]
    assert set(reg.commands) == {COMMAND_ANNOTATE, COMMAND_LIGHT_LIMIT, *show}
    assert all(n.startswith("EnvyDepth.") for n in reg.commands)
    assert reg.commands[COMMAND_ANNOTATE].displayName == "Annotate Dome Light…"
    assert reg.commands[show[1]].displayName == "Show Emissive Representation"
    assert list(ui.menus) == [MENU] == ["EnvyDepth"]
    assert ui.menus[MENU].items == [COMMAND_ANNOTATE, "---", *show, "---", COMMAND_LIGHT_LIMIT]
    calls = []

    class Annotator:
        def annotate(self):
            calls.append("annotate")

        def explain_light_limit(self):
            calls.append("limit")

    logic._annotator = Annotator()
    reg.commands[COMMAND_ANNOTATE].run(api)
    reg.commands[COMMAND_LIGHT_LIMIT].run(api)
    assert calls == ["annotate", "limit"]


# ------------------------------------------------------- adapter on stages

@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A user's stage with a rotated DomeLight whose texture is the room probe."""
    d = tmp_path_factory.mktemp("scene")
    rad, _, _ = synthetic.box_room().render(64, 128)
    (d / "tex").mkdir()
    write_probe_exr(d / "tex" / "room.exr", rad)
    stage_path = d / "shot.usda"
    stage = Usd.Stage.CreateNew(str(stage_path))
    UsdGeom.Xform.Define(stage, "/World")
    UsdGeom.Cube.Define(stage, "/World/Box")
    dome = UsdLux.DomeLight.Define(stage, "/World/Sky")
    dome.CreateTextureFileAttr(Sdf.AssetPath("./tex/room.exr"))
    dome.CreateTextureFormatAttr("latlong")
    UsdGeom.Xformable(dome).AddRotateYOp().Set(90.0)
    stage.GetRootLayer().Save()
    return stage_path


def _output_stage(folder: Path, texture: Path) -> Path:
    doc = synthetic.room_annotation(synthetic.box_room(), probe=str(texture))
    ann = parse_annotations(doc, source=folder / "doc.json")
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        recon = extract(ann)
    out = folder / "shot_envydepth.usdc"
    usd.write_stage(recon, out)
    return out


def test_find_the_dome_and_resolve_its_texture(scene):
    stage = Usd.Stage.Open(str(scene))
    dome = dome_mod.find_dome_light(stage)
    assert dome.GetPath() == "/World/Sky"
    assert dome_mod.find_dome_light(stage, [stage.GetPrimAtPath("/World/Box")]).GetPath() == "/World/Sky"
    assert dome_mod.dome_texture_path(dome) == (scene.parent / "tex" / "room.exr").resolve()
    # a second dome, selected, wins over the first
    other = UsdLux.DomeLight.Define(stage, "/Other")
    assert dome_mod.find_dome_light(stage, [other.GetPrim()]).GetPath() == "/Other"
    with pytest.raises(InputError, match=r"/Other: the DomeLight has no inputs:texture:file"):
        dome_mod.dome_texture_path(other.GetPrim())
    other.CreateTextureFileAttr(Sdf.AssetPath("./tex/missing.exr"))
    with pytest.raises(InputError, match=r"'./tex/missing.exr' does not resolve"):
        dome_mod.dome_texture_path(other.GetPrim())
    other.CreateTextureFileAttr(Sdf.AssetPath("./tex/room.exr"))
    other.CreateTextureFormatAttr("angular")
    with pytest.raises(InputError, match="lat-long probes only"):
        dome_mod.dome_texture_path(other.GetPrim())
    assert dome_mod.find_dome_light(Usd.Stage.CreateInMemory()) is None


@pytest.mark.parametrize("target", ["sublayer", "session"])
def test_author_the_reconstruction_into_the_open_stage(scene, tmp_path, target):
    stage_path = tmp_path / "shot.usda"
    stage_path.write_text(scene.read_text())
    (tmp_path / "tex").symlink_to(scene.parent / "tex")
    stage = Usd.Stage.Open(str(stage_path))
    dome = dome_mod.find_dome_light(stage)
    out = _output_stage(tmp_path, dome_mod.dome_texture_path(dome))
    before = dome_mod.light_count(stage)
    overlay = dome_mod.author_reconstruction(stage, out, dome, target)
    host = stage.GetRootLayer() if target == "sublayer" else stage.GetSessionLayer()
    assert len(host.subLayerPaths) == 1
    assert stage.GetPrimAtPath("/EnvyDepth/Distant").IsA(UsdLux.DomeLight)
    assert stage.GetPrimAtPath("/EnvyDepth/Layers/floor/VPLs")
    assert not stage.GetPrimAtPath("/World/Sky").IsActive()      # its light is now the residual + VPLs
    xf = UsdGeom.Xformable(stage.GetPrimAtPath("/EnvyDepth")).ComputeLocalToWorldTransform(0)
    assert Gf.IsClose(xf, Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d(0, 1, 0), 90)), 1e-9)
    after = dome_mod.light_count(stage)
    assert after > before and after > 16
    assert "HDST_MAX_LIGHTS" in dome_mod.storm_light_warning(after, 16)
    assert dome_mod.storm_light_warning(10, 16) is None
    # a re-export reloads instead of adding the layer again
    dome_mod.author_reconstruction(stage, out, stage.GetPrimAtPath("/World/Sky"), target)
    assert len(host.subLayerPaths) == 1
    if target == "sublayer":
        assert host.subLayerPaths[0] == "./" + overlay.name      # relative: the stage moves with it
        stage.GetRootLayer().Save()
        again = Usd.Stage.Open(str(stage_path))
        assert again.GetPrimAtPath("/EnvyDepth/Layers/floor")
    else:
        assert not stage.GetRootLayer().dirty


def test_the_show_commands_switch_the_representation_in_the_session_layer(scene, tmp_path):
    from usdview_plugin import COMMAND_SHOW, EnvyDepthPluginLogic

    stage_path = tmp_path / "shot.usda"
    stage_path.write_text(scene.read_text())
    (tmp_path / "tex").symlink_to(scene.parent / "tex")
    stage = Usd.Stage.Open(str(stage_path))
    logic, reg = EnvyDepthPluginLogic(), FakePlugRegistry()

    class Api:                                  # stand-in: usdview's stage and status line
        def __init__(self, stage):
            self.stage, self.status = stage, []

        def PrintStatus(self, text):
            self.status.append(text)

    api = Api(stage)
    logic.registerPlugins(reg, api)
    text = reg.commands[COMMAND_SHOW["emissive"]].run(api)
    assert "no EnvyDepth reconstruction" in text and api.status == [text]
    dome = dome_mod.find_dome_light(stage)
    out = _output_stage(tmp_path, dome_mod.dome_texture_path(dome))
    dome_mod.author_reconstruction(stage, out, dome, "session")
    files = {p: p.read_bytes() for p in (stage_path, out)}
    lights_on = dome_mod.light_count(stage)
    assert dome_mod.stage_representations(stage) == (("emissive", "lights"), "lights")

    text = reg.commands[COMMAND_SHOW["emissive"]].run(api)
    assert text.startswith("EnvyDepth: showing the emissive representation (was lights)")
    assert dome_mod.stage_representations(stage)[1] == "emissive"
    assert stage.GetPrimAtPath("/EnvyDepth/Layers/floor/Emissive").IsA(UsdGeom.Mesh)
    assert not stage.GetPrimAtPath("/EnvyDepth/Layers/floor/Lights").IsActive()
    assert dome_mod.light_count(stage) < lights_on
    assert dome_mod.light_count(stage) <= 16                 # the dome (no layer lights)
    assert stage.GetSessionLayer().GetPrimAtPath("/EnvyDepth").variantSelections[
        "representation"] == "emissive"
    reg.commands[COMMAND_SHOW["lights"]].run(api)
    assert dome_mod.light_count(stage) == lights_on
    assert not stage.GetPrimAtPath("/EnvyDepth/Layers/floor/Emissive")
    assert not stage.GetRootLayer().dirty
    assert {p: p.read_bytes() for p in files} == files          # no file written


def test_the_plug_loaded_container_switches_a_real_stage(tmp_path):
    # through the real Plug registry (with the stand-in usdview base class,
    # as in the discovery test above), the command the menu runs
    write_probe_exr(tmp_path / "room.exr", synthetic.box_room().render(64, 128)[0])
    out = _output_stage(tmp_path, tmp_path / "room.exr")
    script = textwrap.dedent(f"""
        import sys, types
        from pxr import Plug, Tf, Usd
        reg = Plug.Registry()
        reg.RegisterPlugins({str(PLUGIN_DIR)!r})
        pkg = types.ModuleType("pxr.Usdviewq"); mod = types.ModuleType("pxr.Usdviewq.plugin")
        class PluginContainer:   # StandInPluginContainer
            pass
        PluginContainer.__module__ = "pxr.Usdviewq.plugin"
        mod.PluginContainer = PluginContainer
        pkg.plugin = mod
        sys.modules["pxr.Usdviewq"] = pkg; sys.modules["pxr.Usdviewq.plugin"] = mod
        Tf.Type.Define(PluginContainer)
        t = Tf.Type.FindByName("usdview_plugin.EnvyDepthContainer")
        reg.GetPluginForType(t).Load()
        container = t.pythonClass()
        class Registry:          # stand-in for usdview's PluginRegistry
            commands = {{}}
            def registerCommandPlugin(self, name, display, callback, description=""):
                self.commands[name] = callback
                return name
        class Api:               # stand-in for usdview's UsdviewApi
            stage = Usd.Stage.Open({str(out)!r})
            def PrintStatus(self, text):
                print("status:", text)
        r, api = Registry(), Api()
        container.registerPlugins(r, api)
        r.commands["EnvyDepth.ShowEmissive"](api)
        prim = api.stage.GetPrimAtPath("/EnvyDepth/Layers/floor/Emissive")
        lights = api.stage.GetPrimAtPath("/EnvyDepth/Layers/floor/Lights")
        print("mesh", prim.GetTypeName(), lights.IsActive())
    """)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0].startswith("status: EnvyDepth: showing the emissive representation (was lights)")
    assert lines[-1] == "mesh Mesh False"


# ------------------------------------------- the annotator with the panel

class FakeDataModel:
    """Stand-in for usdview's root data model: ``stage`` and signalStageReplaced."""

    def __init__(self, stage):
        from envydepth_usd.ui.qt import QtCore, Signal

        class _Signals(QtCore.QObject):
            signalStageReplaced = Signal()

        self._signals = _Signals()
        self.signalStageReplaced = self._signals.signalStageReplaced
        self.stage = stage


class FakeUsdviewApi:
    """Stand-in for usdview's UsdviewApi: the members the plugin uses."""

    def __init__(self, stage, main_window):
        self.dataModel = FakeDataModel(stage)
        self.qMainWindow = main_window
        self.selectedPrims = []
        self.status = []

    @property
    def stage(self):
        return self.dataModel.stage

    def PrintStatus(self, msg):
        self.status.append(msg)


def test_usdview_annotator_docks_the_panel_writes_the_stage_and_follows_replacement(
        qtbot, scene, tmp_path, monkeypatch):
    pytest.importorskip("pytestqt")
    from envydepth_usd.ui.qt import QtWidgets
    from usdview_plugin.adapter import UsdviewAnnotator

    monkeypatch.setenv("ENVYDEPTH_RECOVERY_DIR", str(tmp_path / "rec"))
    stage_path = tmp_path / "shot.usda"
    stage_path.write_text(scene.read_text())
    (tmp_path / "tex").symlink_to(scene.parent / "tex")
    win = QtWidgets.QMainWindow()
    win.setCentralWidget(QtWidgets.QLabel("viewport"))
    qtbot.addWidget(win)
    win.show()
    api = FakeUsdviewApi(None, win)
    annotator = UsdviewAnnotator(api)
    assert not annotator.annotate()
    assert "Open a stage first" in annotator.last_message
    api.dataModel.stage = Usd.Stage.Open(str(stage_path))
    assert annotator.annotate()
    try:
        assert win.dockWidgetArea(annotator.dock) != 0 and annotator.dock.isVisible()
        panel = annotator.panel
        assert panel.doc.probe == (scene.parent / "tex" / "room.exr").resolve()
        from envydepth_usd.ui import model as m
        panel.edit(m.add_stroke, 0, Stroke("include", 4.0, ((0.1, 0.85), (0.4, 0.85))))
        panel.edit(m.add_stroke, 0, Stroke("exclude", 4.0, ((0.1, 0.55), (0.4, 0.55))))
        with qtbot.waitSignal(panel.exported, timeout=120_000):   # generous: a loaded machine is slow
            assert annotator.write() is not None
        stage = api.stage
        assert stage.GetPrimAtPath("/EnvyDepth/Layers/floor/VPLs")
        assert annotator.output_path() == tmp_path / "shot_envydepth.usdc"
        assert stage.GetRootLayer().subLayerPaths[0] == "./shot_envydepth_overlay.usda"
        assert "added to the stage as a new sublayer" in annotator.last_message
        # usdview opens another stage whose dome has another texture
        rad, _, _ = synthetic.outdoor_scene().render(32, 64)
        write_probe_exr(tmp_path / "sky.exr", rad)
        other = Usd.Stage.CreateInMemory()
        d = UsdLux.DomeLight.Define(other, "/Env")
        d.CreateTextureFileAttr(Sdf.AssetPath(str(tmp_path / "sky.exr")))
        panel.ask = lambda kind, text: "discard"
        annotator.last_message = ""
        api.dataModel.stage = other
        api.dataModel.signalStageReplaced.emit()
        assert panel.doc.probe == (tmp_path / "sky.exr").resolve()
        assert annotator.dome_path == "/Env"
        # reopening the first stage continues from the output stage's strokes
        api.dataModel.stage = Usd.Stage.Open(str(stage_path))
        api.dataModel.signalStageReplaced.emit()
        assert annotator.last_message == "", annotator.last_message
        assert len(panel.doc.layers[0].strokes) == 2, (panel.status.text(), panel.doc.probe,
                                                       annotator.texture)
    finally:
        if annotator.panel is not None:
            annotator.panel.shutdown()


# --------------------------------------------------------------- launcher

def test_envydepth_usdview_sets_the_environment_and_explains_a_missing_usdview(tmp_path, monkeypatch):
    from usdview_plugin import launch

    env = launch.plugin_environment({"PXR_PLUGINPATH_NAME": "/other"})
    paths = env["PXR_PLUGINPATH_NAME"].split(os.pathsep)
    # the packages' own folders (in this checkout: its usdview_plugin/ and
    # schemas/, which the editable install maps envydepth_usd.schemas to)
    assert paths == [str(PLUGIN_DIR), str(REPO / "schemas"), "/other"]
    assert env["PYTHONPATH"] == str(REPO)
    # after the user's entries (a full USD build's pxr there must win over
    # usd-core's), and only once
    env = launch.plugin_environment({"PYTHONPATH": os.pathsep.join(["/usd/lib/python", str(REPO)])})
    assert env["PYTHONPATH"].split(os.pathsep) == ["/usd/lib/python", str(REPO)]
    assert launch.plugin_environment({"PYTHONPATH": "/usd/lib/python"})["PYTHONPATH"] \
        == os.pathsep.join(["/usd/lib/python", str(REPO)])
    assert env["HDST_MAX_LIGHTS"] == str(launch.DEFAULT_MAX_LIGHTS)
    assert launch.plugin_environment({"HDST_MAX_LIGHTS": "40"})["HDST_MAX_LIGHTS"] == "40"

    monkeypatch.setenv("PATH", str(tmp_path))            # no usdview anywhere
    from envydepth_usd.cli import main
    assert main(["usdview", "x.usda"]) == 2
    # a usdview stand-in (a script) gets the stage and the environment
    fake = tmp_path / "usdview"
    fake.write_text('#!/bin/sh\necho "$1|$PXR_PLUGINPATH_NAME" > "$RAN_FILE"\n')
    monkeypatch.setenv("RAN_FILE", str(tmp_path / "ran.txt"))
    fake.chmod(0o755)
    stage = tmp_path / "s.usda"
    stage.write_text("#usda 1.0\n")
    assert main(["usdview", str(stage)]) == 0
    ran = (tmp_path / "ran.txt").read_text().strip()
    assert ran.startswith(str(stage) + "|" + str(PLUGIN_DIR))


def test_print_env_sets_up_a_usdview_started_by_hand_the_same_way():
    from usdview_plugin import launch

    base = {k: v for k, v in os.environ.items() if k != "HDST_MAX_LIGHTS"}
    base.update(PXR_PLUGINPATH_NAME="/other", PYTHONPATH="/usd/lib/python")
    want = launch.plugin_environment(base)
    script = ('eval "$("$0" -m envydepth_usd.cli usdview --print-env)" && '
              'printf "%s\\n" "$PXR_PLUGINPATH_NAME" "$PYTHONPATH" "$HDST_MAX_LIGHTS"')
    r = subprocess.run(["sh", "-c", script, sys.executable], capture_output=True, text=True,
                       env=base, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == [want["PXR_PLUGINPATH_NAME"], want["PYTHONPATH"], "512"]
    assert want["PXR_PLUGINPATH_NAME"].endswith(os.pathsep + "/other")


def test_usdview_missing_message_says_how_to_get_one(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))
    from envydepth_usd.cli import main
    assert main(["usdview", "x.usda"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: envydepth usdview: usdview is not installed")
    assert "full USD build" in err and "README" in err
