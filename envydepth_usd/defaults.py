"""Defaults the command line shows in its help, apart from the code that uses them.

``envydepth --help`` names them without importing the selection engine
(numba, scipy), numpy or pxr: each command imports what it runs, when it runs
(ARCHITECTURE.md, "Lazy imports"). The modules that use them re-export them:
:mod:`.selection`, :mod:`.lights`, :mod:`.preview`.
"""

__all__ = ["ENGINES", "DEFAULT_ENGINE", "DEFAULT_BUDGET", "PREVIEW_LIGHTS"]

#: Selection engines (:mod:`.selection`).
ENGINES = ("fast", "fine", "exact")
#: What extract, the CLI and the panel's export use unless told otherwise
#: (with the passes in a Krylov space, the fine node model meets the
#: interactive targets; benchmarks/README.md).
DEFAULT_ENGINE = "fine"
#: Default light budget of a whole stage (``envydepth extract --lights``).
DEFAULT_BUDGET = 4096
#: Cluster lights ``envydepth preview`` renders by default (all layers together).
PREVIEW_LIGHTS = 1024
