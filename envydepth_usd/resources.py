"""Where the files that ship with the package are.

Every lookup of a file that is not Python code goes through here:

- :func:`schema_dir`: the codeless USD schema plugin of ``EnvyDepthLayerAPI``
  (plugInfo.json, generatedSchema.usda, schema.usda).
- :func:`sample_dir`, :func:`sample_annotations`: the bundled samples
  (``envydepth demo``), named in :data:`SAMPLE_NAMES`.
- :func:`usdview_plugin_dir`: the usdview plugin's folder (its plugInfo.json).
- :func:`import_roots`: the folders another Python (usdview's) needs on its
  path to import ``envydepth_usd`` and ``usdview_plugin``.

In the repository the schema and the samples live in the top-level folders
``schemas/`` and ``sample_stages/``; the build maps them to the package data
subpackages ``envydepth_usd.schemas`` and ``envydepth_usd.samples``
(pyproject.toml, ``package-dir``). They are found with
:mod:`importlib.resources`, so the same call works in an installed wheel
(folders inside the package) and in an editable install (setuptools' finder
maps the subpackages onto the repository's folders). A source tree that is
only on ``sys.path``, not installed, has no such mapping: there the folders
beside the package are used.
"""

from __future__ import annotations

import importlib.resources
import importlib.util
from pathlib import Path

from .errors import InputError

__all__ = ["SAMPLE_NAMES", "schema_dir", "sample_dir", "sample_annotations",
           "usdview_plugin_dir", "import_roots"]

#: The bundled samples, each a folder holding ``<name>.json`` and its probe.
SAMPLE_NAMES = ("room", "courtyard", "city")

#: Package data subpackage -> its folder in the repository.
_SOURCE_FOLDERS = {"schemas": "schemas", "samples": "sample_stages"}


def _on_disk(resource, what: str) -> Path:
    # USD's Plug and the image readers need real files; a zipped install
    # (zipimport) has none to give them.
    if not isinstance(resource, Path):
        raise FileNotFoundError(f"{what} is not a folder on disk ({resource!r}); "
                                "install envydepth-usd unzipped, e.g. with pip")
    return resource.resolve()


def _data_folder(sub: str) -> Path:
    try:
        folder = importlib.resources.files(f"{__package__}.{sub}")
    except ModuleNotFoundError:
        # an uninstalled source tree on sys.path: the repository's folder
        folder = Path(__file__).resolve().parent.parent / _SOURCE_FOLDERS[sub]
    return _on_disk(folder, f"{__package__}.{sub}")


def schema_dir() -> Path:
    """The folder of the codeless schema plugin (holds ``plugInfo.json``)."""
    return _data_folder("schemas")


def sample_dir(name: str) -> Path:
    """The folder of the bundled sample ``name`` (one of :data:`SAMPLE_NAMES`).

    Raises
    ------
    InputError
        ``name`` is not a bundled sample.
    """
    if name not in SAMPLE_NAMES:
        raise InputError(f"no bundled sample named {name!r}; choose one of "
                         f"{', '.join(SAMPLE_NAMES)}", "sample")
    return _data_folder("samples") / name


def sample_annotations(name: str) -> Path:
    """The annotation document of the bundled sample ``name``."""
    return sample_dir(name) / f"{name}.json"


def usdview_plugin_dir() -> Path:
    """The folder of the ``usdview_plugin`` package (holds its plugInfo.json).

    Found without importing the package (which would look for usdview).
    """
    spec = importlib.util.find_spec("usdview_plugin")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError("the usdview_plugin package is not installed "
                                "(reinstall envydepth-usd)")
    return Path(next(iter(spec.submodule_search_locations))).resolve()


def import_roots() -> list[Path]:
    """The folders from which ``envydepth_usd`` and ``usdview_plugin`` import.

    The repository root in a checkout, ``site-packages`` in an installed
    wheel: what a separate interpreter (usdview's) needs on ``PYTHONPATH``.
    """
    roots = [Path(__file__).resolve().parent.parent, usdview_plugin_dir().parent]
    return list(dict.fromkeys(roots))
