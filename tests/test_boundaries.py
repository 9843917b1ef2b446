"""The one-way data flow is enforced: the algorithms import neither Qt nor
USD; only envydepth_usd.usd imports pxr; only the shim envydepth_usd/ui/qt.py
imports a Qt binding; the UI's model modules work without Qt."""

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "envydepth_usd"
QT = ("PySide6", "PySide2", "PyQt5", "PyQt6")


def _imports(f: Path):
    for node in ast.walk(ast.parse(f.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for n in names:
            yield n.split(".")[0], node.lineno


def _loaded_after(modules):
    code = ("import sys, " + ", ".join(modules) + "; "
            "bad=[m for m in sys.modules if m.split('.')[0] in ('pxr','PySide6','PySide2')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)


def test_algorithms_import_no_qt_and_no_usd():
    r = _loaded_after(["envydepth_usd.pipeline", "envydepth_usd.selection",
                       "envydepth_usd.primitives", "envydepth_usd.vpl", "envydepth_usd.strokes",
                       "envydepth_usd.annotations", "envydepth_usd.probe",
                       "envydepth_usd.pictures", "envydepth_usd.synthetic", "envydepth_usd.lights",
                       "envydepth_usd.render", "envydepth_usd.preview", "envydepth_usd.vplfile"])
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_ui_model_modules_import_no_qt_and_no_usd():
    r = _loaded_after(["envydepth_usd.ui.model", "envydepth_usd.ui.engine",
                       "envydepth_usd.ui.display", "envydepth_usd.ui.geometry",
                       "envydepth_usd.ui.files"])
    assert r.returncode == 0, r.stdout + r.stderr


def test_only_the_usd_package_imports_pxr_and_only_the_shim_imports_qt():
    offenders = []
    for f in PKG.rglob("*.py"):
        rel = f.relative_to(PKG)
        for top, line in _imports(f):
            if top == "pxr" and rel.parts[0] != "usd":
                offenders.append(f"{rel}:{line} imports pxr")
            if top in QT and rel.as_posix() != "ui/qt.py":
                offenders.append(f"{rel}:{line} imports {top} (use envydepth_usd.ui.qt)")
    assert not offenders
