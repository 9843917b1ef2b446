"""The package's layout: no import cycle, no private name used across
modules, no oversized module, ``pxr`` and Qt each in their one place, and
tests that import no benchmark script (what tests and benchmarks share
lives under ``tests/``).

The import graph is read from the source with ``ast``, every import
statement counted, those inside functions too: a lazy import still runs
the imported module, and two modules that import each other lazily are
one change away from a circle at import time. Importing ``a.b.c`` from a
module outside ``a.b`` also runs ``a.b``'s ``__init__`` (an edge to it).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "envydepth_usd"
PLUGIN = "usdview_plugin"
MAX_LINES = 650
QT_MODULES = {"PySide6", "PySide2", "PyQt5", "PyQt6", "shiboken6", "shiboken2"}

#: Edges the check lets through (none: the panel's worker and the CLI both
#: run envydepth_usd.export).
KNOWN_CYCLE_EDGES: set[tuple[str, str]] = set()


def module_files(top=PACKAGE, root=ROOT):
    """``{module name: path}`` of every module of the package ``top``."""
    out = {}
    for path in sorted((root / top).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _is_package(name, modules):
    return modules.get(name) is not None and modules[name].name == "__init__.py"


def _resolve(node, importer, modules):
    """The absolute module ``node`` (an ``ImportFrom``) imports from."""
    if node.level == 0:
        return node.module or ""
    base = importer.split(".")
    if not _is_package(importer, modules):
        base = base[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(name, path, modules):
    """``[(target module, imported name or None, line)]`` for every import in
    the module, at any depth (``from m import x`` where ``m.x`` is a module
    counts as an import of ``m.x``)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            src = _resolve(node, name, modules)
            for a in node.names:
                sub = f"{src}.{a.name}"
                out.append((sub, None, node.lineno) if sub in modules
                           else (src, a.name, node.lineno))
    return out


def import_graph(modules):
    """Edges between the package's modules: ``{importer: {imported}}``."""
    graph = {m: set() for m in modules}
    for name, path in modules.items():
        for target, _, _ in imports(name, path, modules):
            parts = target.split(".")
            for i in range(2, len(parts) + 1):
                t = ".".join(parts[:i])
                # a parent package that holds the importer is already running
                if t in modules and t != name and not name.startswith(t + "."):
                    if (name, t) not in KNOWN_CYCLE_EDGES:
                        graph[name].add(t)
    return graph


def cycles(graph):
    """Every strongly connected set of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def private_uses(modules, files):
    """``name: line: what`` for each private name (``_x``, not dunder) of a
    package module imported or read by another module of ``files``."""
    out = []

    def private(n):
        return n.startswith("_") and not (n.startswith("__") and n.endswith("__"))

    for name, path in files.items():
        tree = ast.parse(path.read_text(), str(path))
        aliases = {}                       # local name -> package module
        for target, imported, line in imports(name, path, modules):
            if target not in modules or target == name:
                continue
            if imported is not None and private(imported):
                out.append(f"{name}:{line}: imports {target}.{imported}")
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in modules:
                        aliases[a.asname or a.name] = a.name
            elif isinstance(node, ast.ImportFrom):
                src = _resolve(node, name, modules)
                for a in node.names:
                    if f"{src}.{a.name}" in modules:
                        aliases[a.asname or a.name] = f"{src}.{a.name}"
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and private(node.attr)
                    and aliases[node.value.id] != name):
                out.append(f"{name}:{node.lineno}: uses {aliases[node.value.id]}.{node.attr}")
    return out


def benchmark_imports(tests, benchmarks):
    """``file:line: what`` for each import of a script of ``benchmarks`` by a
    module of ``tests``, and each ``sys.path`` change there that names the
    benchmarks folder."""
    scripts = {p.stem for p in benchmarks.glob("*.py")} - {p.stem for p in tests.glob("*.py")}
    out = []

    def names_benchmarks(node, named):
        return (benchmarks.name.lower() in ast.unparse(node).lower()
                or any(isinstance(n, ast.Name) and n.id in named for n in ast.walk(node)))

    for path in sorted(tests.rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        named = set()                        # variables that hold the folder's path
        for _ in range(3):                   # (one holding another: a few rounds)
            for node in ast.walk(tree):
                if isinstance(node, ast.Assign) and names_benchmarks(node.value, named):
                    named |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            out += [f"{path.name}:{node.lineno}: imports {n}" for n in names
                    if n.split(".")[0] in scripts]
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and ast.unparse(node.func.value) == "sys.path"
                    and names_benchmarks(node, named)):
                out.append(f"{path.name}:{node.lineno}: puts {benchmarks.name}/ on sys.path")
    return out


@pytest.fixture(scope="module")
def modules():
    return module_files()


def test_no_import_cycle(modules):
    assert cycles(import_graph(modules)) == []


def test_no_private_name_is_used_across_modules(modules):
    files = dict(modules)
    files.update(module_files(PLUGIN))
    assert private_uses(modules, files) == []


def test_benchmarks_use_only_public_names(modules):
    # A benchmark calling a private helper pins it: it could not be renamed
    # or removed without breaking a script the suite never runs.
    files = {f"benchmarks.{p.stem}": p for p in sorted((ROOT / "benchmarks").glob("*.py"))}
    assert private_uses(modules, files) == []


def test_no_module_is_oversized(modules):
    big = {m: n for m, p in modules.items() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert big == {}


def test_pxr_only_in_the_usd_package_and_qt_only_in_the_ui(modules):
    wrong = []
    for name, path in modules.items():
        for target, _, line in imports(name, path, modules):
            top = target.split(".")[0]
            if top == "pxr" and not name.startswith(f"{PACKAGE}.usd"):
                wrong.append(f"{name}:{line}: pxr")
            if top in QT_MODULES and not name.startswith(f"{PACKAGE}.ui"):
                wrong.append(f"{name}:{line}: {top}")
    assert wrong == []


def test_tests_import_no_benchmark_script():
    assert benchmark_imports(ROOT / "tests", ROOT / "benchmarks") == []


# The checks themselves, on small made-up packages: each finds what it is for.

def _write(tmp_path, files):
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return module_files("pkg", tmp_path)


def test_the_cycle_check_finds_a_lazy_cycle_and_one_through_a_package(tmp_path):
    mods = _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "def f():\n    from .b import g\n",
        "pkg/b.py": "from . import a\n",
        "pkg/sub/__init__.py": "from .x import y\n",
        "pkg/sub/x.py": "from ..c import z\ny = 1\n",
        "pkg/c.py": "from pkg.sub.k import w\nz = 1\n",
        "pkg/sub/k.py": "w = 1\n",
        "pkg/d.py": "from .sub import x\n",
    })
    found = cycles(import_graph(mods))
    assert ["pkg.a", "pkg.b"] in found
    # c imports sub.k, which runs sub's __init__, which imports x, which imports c
    assert ["pkg.c", "pkg.sub", "pkg.sub.x"] in found
    assert len(found) == 2


def test_the_private_check_finds_imports_and_attribute_reads(tmp_path):
    mods = _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "def _h():\n    pass\n\n\ndef __dunder__():\n    pass\n",
        "pkg/b.py": "from .a import _h, __dunder__\n",
        "pkg/c.py": "from . import a\n\n\ndef f():\n    return a._h()\n",
        "pkg/d.py": "import pkg.a as m\nm._h()\n",
    })
    found = private_uses(mods, mods)
    assert found == ["pkg.b:1: imports pkg.a._h", "pkg.c:5: uses pkg.a._h", "pkg.d:2: uses pkg.a._h"]


def test_the_benchmark_check_finds_imports_and_path_changes(tmp_path):
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "bench_x.py").write_text("")
    (tmp_path / "benchmarks" / "shared.py").write_text("")
    _write(tmp_path, {
        "tests/shared.py": "",                           # a test module of that name wins
        "tests/test_a.py": ("import sys\nfrom pathlib import Path\n"
                            "ROOT = Path(__file__).parent.parent\nBENCH = ROOT / 'benchmarks'\n"
                            "sys.path.insert(0, str(BENCH))\n"
                            "import shared\n\n\ndef test_x():\n"
                            "    from bench_x import f\n    import bench_x.sub as s\n"),
        "tests/test_b.py": "import numpy\nsys.path.append('elsewhere')\n",
    })
    found = benchmark_imports(tmp_path / "tests", tmp_path / "benchmarks")
    assert found == ["test_a.py:5: puts benchmarks/ on sys.path", "test_a.py:10: imports bench_x",
                     "test_a.py:11: imports bench_x.sub"]
