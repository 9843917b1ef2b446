"""``envydepth usdview [STAGE]``: usdview with the plugin and the schema.

Sets ``PXR_PLUGINPATH_NAME`` (this package's folder, for plugInfo.json,
and the schema's, for ``EnvyDepthLayerAPI``), ``PYTHONPATH`` and, unless
set, ``HDST_MAX_LIGHTS`` (Storm's light cap; see
:func:`envydepth_usd.usd.dome.storm_light_warning`), then runs ``usdview``.
All the folders come from the installed packages
(:mod:`envydepth_usd.resources`). usdview runs on the Python of the USD
build, which may not see this environment's packages: the folders that
``usdview_plugin`` and ``envydepth_usd`` import from are appended to
``PYTHONPATH``, after the user's entries, so a full build's ``pxr`` named
there still wins over usd-core's. That Python must be able to import the
dependencies (the same Python version). usd-core from PyPI ships no
usdview; without one, the error says where to get a full USD build.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
from pathlib import Path

from envydepth_usd.errors import InputError
from envydepth_usd.resources import import_roots, sample_dir, schema_dir, usdview_plugin_dir

__all__ = ["plugin_environment", "shell_exports", "launch_usdview", "USDVIEW_MISSING",
           "DEFAULT_MAX_LIGHTS"]

DEFAULT_MAX_LIGHTS = 512

USDVIEW_MISSING = (
    "usdview is not installed: usd-core (PyPI) has no usdview. Get a full USD build - "
    "NVIDIA's prebuilt OpenUSD (https://developer.nvidia.com/usd), or build OpenUSD with "
    "`python build_scripts/build_usd.py --imaging --usdview <dir>` - put its bin/ on PATH "
    "and its lib/python on PYTHONPATH, and run this again. To use the plugin with a usdview "
    "you start yourself, see README.md (GUI and usdview)")


def _add(env, name, paths, first):
    old = [p for p in env.get(name, "").split(os.pathsep) if p]
    new = [str(p) for p in paths if str(p) not in old]
    env[name] = os.pathsep.join(new + old if first else old + new)


def plugin_environment(base=None) -> dict:
    """The environment usdview needs to find the plugin and the schema."""
    env = dict(os.environ if base is None else base)
    _add(env, "PXR_PLUGINPATH_NAME", [usdview_plugin_dir(), schema_dir()], first=True)
    _add(env, "PYTHONPATH", import_roots(), first=False)
    env.setdefault("HDST_MAX_LIGHTS", str(DEFAULT_MAX_LIGHTS))
    return env


def shell_exports() -> str:
    """The same environment as ``sh`` lines, for a usdview started by hand:
    ``eval "$(envydepth usdview --print-env)"`` (each keeps what was set)."""
    plug = os.pathsep.join(str(p) for p in (usdview_plugin_dir(), schema_dir()))
    roots = os.pathsep.join(str(p) for p in import_roots())
    return "\n".join([
        f'export PXR_PLUGINPATH_NAME={shlex.quote(plug)}"${{PXR_PLUGINPATH_NAME:+:$PXR_PLUGINPATH_NAME}}"',
        f'export PYTHONPATH="${{PYTHONPATH:+$PYTHONPATH:}}"{shlex.quote(roots)}',
        f'export HDST_MAX_LIGHTS="${{HDST_MAX_LIGHTS:-{DEFAULT_MAX_LIGHTS}}}"'])


def launch_usdview(stage=None, extra=(), usdview=None) -> int:
    """Run usdview with :func:`plugin_environment`; its exit status.

    Raises
    ------
    InputError
        usdview is not installed, or ``stage`` does not exist.
    """
    exe = usdview or shutil.which("usdview")
    if exe is None:
        raise InputError(USDVIEW_MISSING, "envydepth usdview")
    if stage is None:
        example = sample_dir("room") / "room_256.usdc"
        raise InputError(f"usdview needs a stage to open; give one, e.g. the bundled "
                         f"`envydepth usdview {example}`", "envydepth usdview")
    if not Path(stage).is_file():
        raise InputError("stage file not found", str(stage))
    extra = [a for a in (extra or []) if a != "--"]
    return subprocess.call([exe, str(stage), *extra], env=plugin_environment())
