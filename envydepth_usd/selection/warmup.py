"""Compile every numba kernel into numba's cache once per install.

``python -m envydepth_usd.selection.warmup`` (the set-up runs it) takes
about 12 s, so that neither the first selection of ``envydepth extract``, its
light-budget reduction (:mod:`envydepth_usd.lightcuts`), its proxy meshes'
quads and points (:mod:`envydepth_usd.stage_kernels`) nor the panel's first
stroke waits for the compiler. It lives apart from
:mod:`.kernels` because it runs the engine, which imports the kernels.
"""

from __future__ import annotations

import time

import numpy as np

from .. import synthetic
from ..annotations import Stroke
from ..lights import reduce_vpls
from ..stage_kernels import padded_bounds, proxy_quads, vpl_widths
from ..reconstruction import VPLSet
from ..strokes import rasterize_strokes
from .engine import select
from .exact import propagate_exact, range_guide
from .session import SelectionSession

__all__ = ["warm_up"]


def warm_up() -> float:
    """Run the engines on a small synthetic probe (the fine and fast node
    models, the exact filter, a session stroke and its preview, the strokes'
    rasterisation) and the light-budget reduction, so that every kernel is
    compiled into the cache, then the emissive representation's. Returns the
    seconds it took."""
    t0 = time.perf_counter()
    rad = synthetic.box_room().render(128, 256)[0]
    strokes = [Stroke("include", 4.0, ((0.2, 0.85), (0.3, 0.85))),
               Stroke("exclude", 4.0, ((0.2, 0.5), (0.3, 0.5)))]
    seeds = rasterize_strokes(strokes, 128, 256)
    for engine in ("fine", "fast"):
        select(range_guide(rad), seeds, engine=engine)
    propagate_exact(range_guide(rad[::16, ::16]), seeds[::16, ::16], iterations=2)
    session = SelectionSession(rad, 1, preview_width=128)
    session.add_stroke(0, strokes[0])
    session.update()
    session.add_stroke(0, strokes[1])
    session.update()
    # the light-budget reduction, on mirrored VPLs (whose ties take every path)
    x = np.linspace(-1.0, 1.0, 64)
    p = np.stack([x, np.full(64, -1.5), np.abs(x)], axis=1)
    n = np.tile([0.0, 1.0, 0.0], (64, 1))
    reduce_vpls(VPLSet(p, n, np.ones((64, 3)), np.ones((64, 3)), np.ones(64), np.ones(64),
                       np.zeros((64, 2), np.int64)), 16)
    # the stage's mesh and points
    proxy_quads(np.argwhere(np.ones((3, 4), bool)), np.ones((12, 3)), (3, 4))
    vpl_widths(p, np.ones(64), np.ones(64))
    padded_bounds(p), padded_bounds(p, np.ones(64))
    _warm_emissive()
    return time.perf_counter() - t0


def _warm_emissive():
    """The emissive representation's kernels: a small box room's meshes and
    textures, and a fill whose hole is large enough to go down two levels
    of its multiresolution solve (float32 and float64 pulls)."""
    import warnings

    from ..annotations import parse_annotations
    from ..emissive import emissive_representation
    from ..emissive.fill import fill_dome
    from ..errors import EnvyDepthWarning
    from ..pipeline import extract
    from ..probe import probe_from_array

    room = synthetic.box_room()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        rec = extract(parse_annotations(synthetic.room_annotation(room, window_distance=3.0)),
                      probe=probe_from_array(room.render(64, 128)[0]))
    emissive_representation(rec)
    hole = np.zeros((512, 1024), dtype=bool)
    hole[150:, :] = True
    fill_dome(np.ones((512, 1024, 3), dtype=np.float32), hole)


if __name__ == "__main__":
    print(f"envydepth: selection kernels compiled and cached in {warm_up():.1f} s")
