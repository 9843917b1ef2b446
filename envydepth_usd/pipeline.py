"""The extraction pipeline: probe -> strokes -> selection -> primitives -> VPLs.

:func:`extract` runs the whole one-way flow on a validated annotation
document and returns a :class:`~envydepth_usd.reconstruction.Reconstruction`;
writing it as USD is :mod:`.usd`'s job. Degenerate but answerable cases (an
empty selection, rays that miss their primitive) are warnings
(:class:`~envydepth_usd.errors.EnvyDepthWarning`); user errors are
:class:`~envydepth_usd.errors.InputError` naming the layer.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from . import primitives as prim
from .annotations import Annotations
from .errors import EnvyDepthWarning, InputError
from .latlong import pixel_directions_at, row_solid_angles
from .reconstruction import LayerResult, Reconstruction, VPLSet
from .selection import (DEFAULT_ENGINE, ENGINES, EXACT_MAX_PIXELS, partition, propagate_exact, range_guide,
                        select, threshold)
from .selection.guard import brightness, guard_seeds
from .strokes import rasterize_strokes
from .sun import sources_for
from .vpl import make_vpls

__all__ = ["extract", "compute_selections", "STAGES"]

#: Stage names reported to ``progress`` and in ``Reconstruction.timings``.
STAGES = ("probe", "strokes", "selection", "primitives", "residual")


def _progress(progress, stage, fraction, message=""):
    if progress is not None:
        progress(stage, float(fraction), message)


def compute_selections(annotations: Annotations, radiance, *, engine=DEFAULT_ENGINE,
                       progress=None, work_height=None, selections=None, excluded=None):
    """Seeds and binary selections of every layer (before the partition).

    The seeds are the strokes' (eq. 6) with the brightness guard's held
    exclude seeds (:mod:`.selection.guard`), as the panel's
    :class:`~envydepth_usd.selection.SelectionSession` builds them.
    ``excluded`` (``(H, W)`` bool, optional): pixels held as exclude seeds of
    every layer (a distant source's, :mod:`.sun`), so no layer selects them.

    ``selections``, if given (``(K, H, W)`` bool at the probe's size), are
    taken as they are (the panel's interactive session, resampled for its 3D
    preview): only the seeds are rasterised.

    Returns
    -------
    seeds : (K, H, W) float32
    selections : (K, H, W) bool
    """
    if engine not in ENGINES:
        raise InputError(f"unknown selection engine {engine!r}; expected one of {', '.join(ENGINES)}",
                         "--selection")
    h, w = radiance.shape[:2]
    if engine == "exact" and h * w > EXACT_MAX_PIXELS:
        raise InputError(f"the exact engine builds an N x N kernel and is for probes of at most "
                         f"{EXACT_MAX_PIXELS} pixels; this one is {w}x{h}. Use the sub-sampled "
                         "engine (fine, the default, or fast) or a downsampled probe", "--selection exact")
    layers = annotations.layers
    params = annotations.selection.resolved()
    seeds = np.zeros((len(layers), h, w), dtype=np.float32)
    for k, lay in enumerate(layers):
        if lay.strokes:
            seeds[k] = rasterize_strokes(lay.strokes, h, w)
        _progress(progress, "strokes", (k + 1) / max(len(layers), 1))
    if selections is not None:
        selections = np.asarray(selections, dtype=bool)
        if selections.shape != (len(layers), h, w):
            raise ValueError(f"selections of shape {selections.shape}, expected "
                             f"{(len(layers), h, w)}")
        if excluded is not None:
            selections = selections & ~np.asarray(excluded, dtype=bool)
        _progress(progress, "selection", 1.0)
        return seeds, selections
    seeds = guard_seeds(seeds, brightness(radiance), params["guard_ratio"])
    if excluded is not None:
        seeds[:, np.asarray(excluded, dtype=bool)] = -1.0
    active = [k for k in range(len(layers)) if (seeds[k] > 0).any()]
    selections = np.zeros((len(layers), h, w), dtype=bool)
    if active:
        guide = range_guide(radiance)
        kw = dict(sigma_r=params["sigma_r"], sigma_s=params["sigma_s"],
                  iterations=int(params["iterations"]))
        if engine == "exact":
            selections[active] = threshold(propagate_exact(guide, seeds[active], **kw),
                                           params["epsilon"])
        else:
            selections[active] = select(guide, seeds[active], engine=engine,
                                        epsilon=params["epsilon"], work_height=work_height,
                                        progress=lambda f: _progress(progress, "selection", f),
                                        **kw)
    _progress(progress, "selection", 1.0)
    return seeds, selections


def _layer_where(annotations, k, lay):
    where = f"layers[{k}] ({lay.name!r})"
    return f"{annotations.source}: {where}" if annotations.source else where


def extract(annotations: Annotations, *, probe=None, engine: str = DEFAULT_ENGINE,
            progress=None, work_height=None, selections=None) -> Reconstruction:
    """Run the whole extraction.

    Parameters
    ----------
    annotations : Annotations
        A validated document (see :func:`~envydepth_usd.annotations.load_annotations`).
    probe : Probe, optional
        The probe, if already loaded; else it is read from
        ``annotations.probe_path()`` in ``annotations.probe_colorspace``.
    engine : {'fast', 'fine', 'exact'}
        Selection engine (see :mod:`.selection`; ``fine`` and ``fast``: the
        sub-sampled engine with that node model).
    progress : callable, optional
        ``progress(stage, fraction, message)``; ``stage`` is one of :data:`STAGES`.
    selections : (K, H, W) bool ndarray, optional
        Selections already computed (see :func:`compute_selections`).

    Returns
    -------
    Reconstruction
    """
    timings = {}
    t0 = time.perf_counter()
    if probe is None:
        from .probe import read_probe
        try:
            probe = read_probe(annotations.probe_path(), annotations.probe_colorspace)
        except InputError as e:
            if e.where != "probe_colorspace":
                raise
            # The name is the document's: say which document.
            doc = f"{annotations.source}: " if annotations.source else ""
            raise InputError(e.detail, f"{doc}probe_colorspace") from None
    radiance = np.asarray(probe.radiance, dtype=np.float32)
    h, w = radiance.shape[:2]
    _progress(progress, "probe", 1.0, f"{w}x{h}")
    timings["probe"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    suns = sources_for(annotations, radiance)
    excluded = np.zeros((h, w), dtype=bool)
    for s in suns:
        excluded |= s.pixels
    timings["sun"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    seeds, selections = compute_selections(annotations, radiance, engine=engine,
                                           progress=progress, work_height=work_height,
                                           selections=selections,
                                           excluded=excluded if suns else None)
    timings["selection"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    owner = partition(selections)
    # Directions and solid angles of the owned pixels only, from per-row and
    # per-column tables: the same values as the whole maps' (H, W, 3) rows.
    row_omega = row_solid_angles(h, w)
    flat_radiance = radiance.reshape(-1, 3)
    layers = annotations.layers
    results: list[LayerResult] = []
    owned_masks = [owner == k for k in range(len(layers))]
    local_union = np.zeros((h, w), dtype=bool)
    for k, lay in enumerate(layers):
        where = _layer_where(annotations, k, lay)
        owned = owned_masks[k]
        n_owned = int(owned.sum())
        if n_owned == 0:
            if not (seeds[k] > 0).any():
                why = "it has no include stroke"
            elif selections[k].any():
                why = "every pixel it selected belongs to an earlier layer"
            else:
                why = "its propagation selected nothing"
            warnings.warn(f"{where}: the selection is empty ({why}); the layer adds nothing",
                          EnvyDepthWarning, stacklevel=2)
        p = lay.primitive
        if not p.is_local or n_owned == 0:
            results.append(LayerResult(layer=lay, selection=owned,
                                       local=np.zeros((h, w), dtype=bool),
                                       vpls=VPLSet.empty()))
            _progress(progress, "primitives", (k + 1) / len(layers))
            continue
        # np.nonzero's rows and columns, from the flat indices (faster)
        flat = np.flatnonzero(owned)
        rows = np.repeat(np.arange(h), np.count_nonzero(owned, axis=1))
        cols = flat - rows * w
        d = pixel_directions_at(h, w, rows, cols)
        if p.type == "horizontal_plane":
            hits = prim.intersect_horizontal_plane(d, p.params["height"], p.max_distance)
        elif p.type == "vertical_plane":
            hits = prim.intersect_vertical_plane(d, p.params["distance"],
                                                 weights=row_omega[rows],
                                                 max_distance=p.max_distance, where=where)
        elif p.type == "extrusion":
            ref_name = p.params["reference"]
            ref_k = next(i for i, l in enumerate(layers) if l.name == ref_name)
            ref_height = layers[ref_k].primitive.params["height"]
            hits = prim.intersect_extrusion(d, cols, owned, owned_masks[ref_k], ref_height,
                                            max_distance=p.max_distance, where=where,
                                            reference_name=ref_name)
        else:  # pragma: no cover - validated by annotations
            raise InputError(f"unknown primitive type {p.type!r}", where)
        ok = hits.hit
        missed = int((~ok).sum())
        if missed:
            extra = f" or lie beyond max_distance {p.max_distance} m" if p.max_distance else ""
            warnings.warn(f"{where}: {missed} of {n_owned} selected pixels miss the "
                          f"{p.type}{extra}; they stay in the distant light",
                          EnvyDepthWarning, stacklevel=2)
        if missed:
            d, rows, cols, flat = d[ok], rows[ok], cols[ok], flat[ok]
            t, normals = hits.t[ok], hits.normals[ok]
        else:                           # every ray hits: no gathers
            t, normals = hits.t, hits.normals
        vpls = make_vpls(d, t, normals, flat_radiance[flat], row_omega[rows],
                         np.column_stack([rows, cols]))
        local = np.zeros((h, w), dtype=bool)
        local.reshape(-1)[flat] = True
        local_union.reshape(-1)[flat] = True
        results.append(LayerResult(layer=lay, selection=owned, local=local, vpls=vpls,
                                   missed=missed, geometry=hits.geometry))
        _progress(progress, "primitives", (k + 1) / len(layers))
    timings["primitives"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    residual = radiance.copy()
    residual[local_union] = 0.0
    for s in suns:                      # the sky the dome keeps where a source was
        residual[s.pixels] = s.fill
    timings["residual"] = time.perf_counter() - t0
    _progress(progress, "residual", 1.0)
    return Reconstruction(annotations=annotations, radiance=radiance, residual=residual,
                          owner=owner, layers=results, timings=timings, suns=suns)
