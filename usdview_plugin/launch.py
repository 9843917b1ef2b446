"""``envydepth usdview [STAGE]``: usdview with the plugin and the schema.

Sets ``PXR_PLUGINPATH_NAME`` (this folder, for plugInfo.json, and
``schemas/`` for ``EnvyDepthLayerAPI``), ``PYTHONPATH`` (the repository
root, so ``usdview_plugin`` and ``envydepth_usd`` import) and, unless set,
``HDST_MAX_LIGHTS`` (Storm's light cap; see
:func:`envydepth_usd.usd.dome.storm_light_warning`), then runs ``usdview``.
usd-core from PyPI ships no usdview; without one, the error says where to
get a full USD build.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from envydepth_usd.errors import InputError

__all__ = ["plugin_environment", "launch_usdview", "PLUGIN_DIR", "USDVIEW_MISSING",
           "DEFAULT_MAX_LIGHTS"]

PLUGIN_DIR = Path(__file__).resolve().parent
REPO_ROOT = PLUGIN_DIR.parent
SCHEMA_DIR = REPO_ROOT / "schemas"
DEFAULT_MAX_LIGHTS = 512

USDVIEW_MISSING = (
    "usdview is not installed: usd-core (PyPI) has no usdview. Get a full USD build - "
    "NVIDIA's prebuilt OpenUSD (https://developer.nvidia.com/usd), or build OpenUSD with "
    "`python build_scripts/build_usd.py --imaging --usdview <dir>` - put its bin/ on PATH "
    "and its lib/python on PYTHONPATH, and run this again. To use the plugin with a usdview "
    "you start yourself, see README.md (GUI and usdview)")


def _prepend(env, name, *paths):
    old = env.get(name)
    env[name] = os.pathsep.join([str(p) for p in paths] + ([old] if old else []))


def plugin_environment(base=None) -> dict:
    """The environment usdview needs to find the plugin and the schema."""
    env = dict(os.environ if base is None else base)
    _prepend(env, "PXR_PLUGINPATH_NAME", PLUGIN_DIR, SCHEMA_DIR)
    _prepend(env, "PYTHONPATH", REPO_ROOT)
    env.setdefault("HDST_MAX_LIGHTS", str(DEFAULT_MAX_LIGHTS))
    return env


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
        raise InputError("usdview needs a stage to open; give one, e.g. "
                         "`envydepth usdview sample_stages/room/room_256.usdc`", "envydepth usdview")
    if not Path(stage).is_file():
        raise InputError("stage file not found", str(stage))
    extra = [a for a in (extra or []) if a != "--"]
    return subprocess.call([exe, str(stage), *extra], env=plugin_environment())
