"""Package data, installed as ``envydepth_usd.samples``: the bundled samples
of ``envydepth demo`` (``room/``, ``courtyard/``, ``city/``). Found with
:func:`envydepth_usd.resources.sample_dir`; no Python code here
(``scripts/make_samples.py`` regenerates them)."""
