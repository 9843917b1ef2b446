"""The one-way data flow is enforced: the algorithms import neither Qt nor
USD; only envydepth_usd.usd imports pxr."""

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "envydepth_usd"


def test_algorithms_import_no_qt_and_no_usd():
    code = ("import sys, envydepth_usd.pipeline, envydepth_usd.selection, envydepth_usd.primitives, "
            "envydepth_usd.vpl, envydepth_usd.strokes, envydepth_usd.annotations, envydepth_usd.probe, "
            "envydepth_usd.pictures, envydepth_usd.synthetic, envydepth_usd.lights, "
            "envydepth_usd.render, envydepth_usd.preview, envydepth_usd.vplfile; "
            "bad=[m for m in sys.modules if m.split('.')[0] in ('pxr','PySide6','PySide2')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_only_the_usd_package_imports_pxr():
    offenders = []
    for f in PKG.rglob("*.py"):
        if "usd" in f.relative_to(PKG).parts[:1]:
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            if any(n.split(".")[0] in ("pxr", "PySide6", "PySide2") for n in names):
                offenders.append(f"{f.name}:{node.lineno}")
    assert not offenders
