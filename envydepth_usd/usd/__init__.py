"""USD output: the only package of the project that imports ``pxr``.

It writes a :class:`~envydepth_usd.reconstruction.Reconstruction` as an output
stage, format 2 (docs/formats/output-stage.md), and reads one back:

- :func:`write_stage` (:mod:`.author`): the stage plus its textures (the
  residual, and the ``emissive`` representation's, :mod:`.emissive`),
  written atomically.
- :func:`read_stage` (:mod:`.read`): the annotation document, the VPL sets and
  the layers' schema attributes of a stage, as :class:`StageContents`.
- :func:`describe_stage` (:mod:`.read`): a human summary for ``envydepth info``.
- :func:`read_stage_lights` (:mod:`.read`, :mod:`.lights`): the authored
  renderer-facing lights of one ``lightRepresentation`` variant.
- :func:`~.emissive.select_representation`: switch a stage file between its
  ``lights`` and ``emissive`` representations.
- :func:`register_schema`: make the project's codeless API schema
  ``EnvyDepthLayerAPI`` (:data:`SCHEMA_DIR`, shipped with the package) known
  to USD.

The writer (:mod:`.author`) and the reader (:mod:`.read`) are imported on
first use of their names (``usd.write_stage``, ``usd.read_stage``,
``usd.author``, ...): reading a stage (``envydepth info``) imports neither
the writer nor what only the writer needs (``tests/test_startup.py``).

Schema registration
-------------------
USD builds its schema registry once, the first time a schema is looked up
(defining or opening typed prims, applying an API schema). A codeless schema
plugin registered after that is not seen by the running process. So
importing this package registers :data:`SCHEMA_DIR` with
``Plug.Registry().RegisterPlugins`` straight away: import
``envydepth_usd.usd`` before touching ``pxr`` anywhere else. Tools that load
USD themselves (usdview) should instead put that folder on
``PXR_PLUGINPATH_NAME`` (``envydepth usdview`` does).

If the registry was already built without the schema, writing still produces
the same file (the API schema is recorded in ``apiSchemas`` and every
attribute is authored with its schema type), but ``HasAPI`` and the fallback
values are unavailable in that process; :func:`register_schema` then returns
False and :func:`write_stage` warns once.
"""

from __future__ import annotations

from pxr import Plug

from ..resources import schema_dir

__all__ = ["SCHEMA_DIR", "LAYER_API", "register_schema", "schema_available",
           "write_stage", "read_stage", "describe_stage", "StageContents",
           "read_stage_lights"]

#: Folder holding the codeless schema plugin (plugInfo.json,
#: generatedSchema.usda, schema.usda): package data, see
#: :func:`envydepth_usd.resources.schema_dir`.
SCHEMA_DIR = schema_dir()

#: Name of the applied API schema on each layer prim (its schema identifier).
LAYER_API = "EnvyDepthLayerAPI"

#: Name of the plugin in schemas/plugInfo.json.
_PLUGIN_NAME = "envyDepthUsd"

_registered = False


def _register_plugin() -> None:
    """Register ``SCHEMA_DIR`` with Plug once; touches nothing but Plug."""
    global _registered
    if _registered:
        return
    plug_info = SCHEMA_DIR / "plugInfo.json"
    if not plug_info.is_file():
        raise FileNotFoundError(
            f"the EnvyDepth schema plugin is missing: {plug_info} not found")
    registry = Plug.Registry()
    # It may be registered already (PXR_PLUGINPATH_NAME, or a copy
    # elsewhere); registering a second plugin of the same name only warns.
    if registry.GetPluginWithName(_PLUGIN_NAME) is None:
        registry.RegisterPlugins(str(SCHEMA_DIR))
    _registered = True


def register_schema() -> bool:
    """Register the project's schema plugin with USD (idempotent).

    Importing this package already does it; calling it again is harmless.

    Returns
    -------
    bool
        True when ``EnvyDepthLayerAPI`` is known to the schema registry of this
        process, False when the registry was built before the plugin was
        registered (see the module docstring).

    Raises
    ------
    FileNotFoundError
        When the schema's ``plugInfo.json`` is missing (a broken install).
    """
    _register_plugin()
    return schema_available()


def schema_available() -> bool:
    """Whether ``EnvyDepthLayerAPI`` is in this process's schema registry.

    Builds the registry if nothing built it yet, so call it only after the
    plugin is registered (importing this package does that).
    """
    from pxr import Usd
    return Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(LAYER_API) is not None


# Register before anything can build the schema registry. Only Plug is
# touched here; the registry is built later, when the first stage is made.
_register_plugin()

_READER = ("read_stage", "describe_stage", "StageContents", "read_stage_lights")


def __getattr__(name: str):
    """The writer and the reader, imported on first use (PEP 562): ``envydepth
    info`` reads a stage without importing the writer (the light-budget
    reduction, the texture writes), an extraction writes one without the
    reader."""
    if name in ("write_stage", "author"):
        from .author import write_stage  # noqa: F401  (binds the submodule too)
    elif name in (*_READER, "read"):
        from .read import read_stage  # noqa: F401
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = globals()["author" if name in ("write_stage", "author") else "read"]
    return module if name in ("author", "read") else getattr(module, name)


def __dir__():
    """The module's names, the lazy ones included."""
    return sorted({*globals(), *__all__, "author", "read"})
