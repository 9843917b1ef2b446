"""Package data, installed as ``envydepth_usd.schemas``: the codeless USD
schema plugin of ``EnvyDepthLayerAPI`` (``schema.usda``, the source;
``generatedSchema.usda`` and ``plugInfo.json``, its runtime form). Found with
:func:`envydepth_usd.resources.schema_dir`; no Python code here."""
