"""The paper's filter as the tests' reference, computed once per test run.

``propagate_exact`` is the dense, literal form of eq. 7-8 (it is itself
checked against explicit loops over pixel pairs in test_selection.py). At the
sizes the agreement tests use it takes seconds a call, and several tests
compare different engines against the same filter result, so the results
are kept for the run, keyed on the exact bytes of the inputs: a cached
result is the very array a fresh call would return.
"""

from __future__ import annotations

import hashlib

import numpy as np

from envydepth_usd import selection as sel

_results: dict[tuple, np.ndarray] = {}


def _key(name, guide, seeds, kwargs):
    h = hashlib.sha1()
    for a in (guide, seeds):
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return (name, h.hexdigest(), tuple(sorted(kwargs.items())))


def _cached(name, fn, guide, seeds, kwargs):
    key = _key(name, guide, seeds, kwargs)
    if key not in _results:
        _results[key] = fn(guide, seeds, **kwargs)
    return _results[key].copy()


def propagate_exact(guide, seeds, **kwargs):
    """:func:`envydepth_usd.selection.propagate_exact`, once per distinct input."""
    return _cached("propagate", sel.propagate_exact, guide, seeds, kwargs)


def select_exact(guide, seeds, **kwargs):
    """``select(..., engine="exact")``, once per distinct input."""
    return _cached("select", lambda g, s, **kw: sel.select(g, s, engine="exact", **kw),
                   guide, seeds, kwargs)
