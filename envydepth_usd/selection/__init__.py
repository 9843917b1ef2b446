"""Selection by edit propagation on the sphere (paper, section 4.1).

The artist's strokes are seeds (+1 include, -1 exclude); the paper's
iterative joint bilateral filter spreads them over the probe, stopping at
its edges, and each layer's selection is ``S > epsilon``. The package
reads in the order the data flows:

:mod:`.exact`
    the filter as written (the full N x N kernel, small maps only: the
    tests' reference), the range encoding :func:`range_guide` and the
    contract both engines share;
:mod:`.workgrid`
    the sub-sampled grid the engine iterates on, with fewer cells toward
    the poles, and its cells' neighbourhoods;
:mod:`.nodes`
    how a cell stands for its pixels (its representatives and nodes, the
    node models ``fine`` and ``fast``);
:mod:`.operator`
    the filter between nodes as one sparse matrix;
:mod:`.passes`
    the passes, in a Krylov space, on two threads;
:mod:`.final_pass`
    the last pass at the probe's own pixels near the boundaries;
:mod:`.guard`
    the brightness guard: held exclude seeds on light far brighter than a
    layer's strokes, which no stroke of it touches;
:mod:`.engine`
    :func:`propagate`, :func:`select`, :func:`threshold` and
    :func:`partition`: the engine the extraction runs;
:mod:`.session` and :mod:`.upsampling`
    the interactive panel's :class:`SelectionSession`, updated stroke by
    stroke, with its preview's upsampling;
:mod:`.kernels` and :mod:`.warmup`
    the compiled loops, and their compilation into the cache at set-up.

Pure numpy/scipy/numba; no Qt.
"""

from .engine import DEFAULT_ENGINE, ENGINES, partition, propagate, select, threshold, work_shape
from .exact import EXACT_MAX_PIXELS, propagate_exact, range_guide
from .guard import GUARD_RATIO, guard_seeds
from .session import SelectionSession

__all__ = ["select", "propagate", "propagate_exact", "partition", "threshold", "range_guide",
           "work_shape", "SelectionSession", "DEFAULT_ENGINE", "ENGINES", "EXACT_MAX_PIXELS",
           "guard_seeds", "GUARD_RATIO"]
