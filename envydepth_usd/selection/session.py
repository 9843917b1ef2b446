"""Incremental edit propagation: the engine behind an interactive panel.

A :class:`SelectionSession` keeps everything about one probe that does not
change while the artist paints: the range encoding, a preview work grid, its
filter matrix and each layer's solution. A new stroke re-rasterises only
that stroke, rebuilds the filter matrix only if the stroke moved a work-grid
cell's representative pixel (:func:`.nodes.representatives`), iterates
only the layer that changed (the others keep their solution until
:meth:`~SelectionSession.full`), and upsamples it to a *preview* resolution
(what the panel shows).

What the stroke does not change is kept, and the stroke visits only its own
pixels: the held shares (each layer's seeded-pixel count and seed sum per
cell), the representatives, the cell modes (recomputed only in the rows of
the cells whose representative moved) and the upsampling weights
(:mod:`.upsampling`). All of it is bit for bit what a fresh session
computes from the same strokes (``tests/test_session.py``).

The preview grid is regular (``wc`` cells in every row), and its pitch is
one spatial standard deviation (:data:`PREVIEW_PITCH_RATIO`), coarser than
the extraction's, so that a stroke updates at interactive rates (measured by
``benchmarks/bench_selection.py``); its agreement with the full result is
tested (``tests/test_session.py``). :meth:`SelectionSession.full` gives
the full-resolution selections, the same as :func:`.engine.select` (what
``envydepth extract`` computes).

Pure numpy/scipy; no Qt.
"""

from __future__ import annotations

import numpy as np

from ..annotations import SELECTION_DEFAULTS, Stroke
from ..strokes import stroke_mask
from . import upsampling
from .engine import select, work_shape
from .exact import range_guide
from .guard import ascent_roots, brightness, guard_cores, guarded_pixels
from .nodes import cell_modes, nearest_seeded
from .operator import update_work_operator, work_operator_build
from .passes import pixel_holding, run_passes
from .workgrid import work_grid

__all__ = ["SelectionSession", "PREVIEW_PITCH_RATIO"]

#: Preview work-grid pitch: the spatial standard deviation divided by this.
PREVIEW_PITCH_RATIO = 1.0


def _nearest_indices(n_from: int, n_to: int) -> np.ndarray:
    """Index of the source sample nearest each of ``n_to`` target centres."""
    return np.minimum(((np.arange(n_to) + 0.5) * n_from / n_to).astype(np.int64), n_from - 1)


class SelectionSession:
    """Selections of ``n_layers`` layers on one probe, updated stroke by stroke.

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
        The probe in the working space.
    n_layers : int
    params : dict, optional
        ``sigma_r``, ``sigma_s``, ``iterations``, ``epsilon``, ``guard_ratio``
        (defaults: :data:`~envydepth_usd.annotations.SELECTION_DEFAULTS`).
    preview_width : int, optional
        Width of the preview selections :meth:`update` returns (default:
        the probe's width, at most 800).
    """

    def __init__(self, radiance, n_layers: int, params: dict | None = None,
                 preview_width: int | None = None):
        p = dict(SELECTION_DEFAULTS)
        p.update(params or {})
        self.params = p
        self.guide = range_guide(radiance)
        self.h, self.w = self.guide.shape[:2]
        std = np.sqrt(p["sigma_s"] / 2.0)
        self.hc, self.wc = work_shape(self.h, self.w, p["sigma_s"],
                                          int(np.ceil(PREVIEW_PITCH_RATIO * np.pi / std)))
        pw = min(self.w, preview_width or 800)
        pw -= pw % 2
        self.preview_shape = (pw // 2, pw)
        self._pr = _nearest_indices(self.h, pw // 2)
        self._pc = _nearest_indices(self.w, pw)
        self._preview_guide = np.ascontiguousarray(self.guide[self._pr][:, self._pc])
        self.include = np.zeros((n_layers, self.h, self.w), dtype=bool)
        self.exclude = np.zeros((n_layers, self.h, self.w), dtype=bool)
        # the brightness guard's held exclude seeds (guard.py), per layer
        self.guarded = np.zeros((n_layers, self.h, self.w), dtype=bool)
        self._bright = brightness(radiance)
        self._roots = None                   # guard.ascent_roots, once a core needs them
        self._seeds = np.zeros((n_layers, self.h, self.w), dtype=np.float32)
        self._seeded = np.zeros((self.h, self.w), dtype=bool)     # by any layer
        self._coarse = np.zeros((self.hc * self.wc, n_layers))
        # The point sub-sampling's held shares, kept up to date stroke by
        # stroke (the pooled case, work grid coarser than the probe): each layer's
        # seeded-pixel count and seed sum per cell, and each cell's
        # representative with its distance from the cell's centre (inf: no
        # seeded pixel, the centre pixel represents it).
        n = self.hc * self.wc
        self._pooled = (self.hc, self.wc) != (self.h, self.w)
        grid = work_grid(self.h, self.w, self.hc, self.wc, reduced=False)
        self._count = grid.pixel_counts()
        self._n_held = np.zeros((n, n_layers), np.int64)
        self._seed_sum = np.zeros((n, n_layers), np.int64)
        rs, cs = grid.centre_pixels()
        self._centre_rep = rs * self.w + cs
        self._rep = self._centre_rep.copy()
        self._rep_dist = np.full(n, np.inf)
        self._new_seeded = []                # newly seeded pixels not yet in _rep
        self._rep_stale = False              # _rep needs a recount (a stroke was removed)
        self._op_rep = None                  # the representatives of _P, _taps, _modes
        self._taps = None
        self._gc = None
        self._P = None
        self._dirty = set(range(n_layers))
        self._preview = np.zeros((n_layers,) + self.preview_shape, dtype=bool)

    # ------------------------------------------------------------------ edits
    @property
    def n_layers(self) -> int:
        return self.include.shape[0]

    def seeds(self, k=None) -> np.ndarray:
        """Seeds (eq. 6) of layer ``k`` (or all layers): exclude wins, and
        the guard's pixels (:attr:`guarded`) are held excluded."""
        return (self._seeds if k is None else self._seeds[k]).copy()

    def _cells(self, flat):
        r, c = np.divmod(flat, self.w)
        return (r * self.hc // self.h) * self.wc + (c * self.wc // self.w)

    def _guard(self, k) -> np.ndarray:
        """Layer ``k``'s guarded pixels for its strokes now
        (:func:`.guard.guarded_pixels`, as the extraction computes them)."""
        include = self.include[k] & ~self.exclude[k]
        ratio = self.params["guard_ratio"]
        cores = guard_cores(self._bright, include, ratio)
        if not cores.any():
            return cores
        if self._roots is None:
            self._roots = ascent_roots(self._bright)
        return guarded_pixels(self._bright, include, ratio, roots=self._roots, cores=cores)

    def add_stroke(self, k: int, stroke: Stroke) -> None:
        """Paint one stroke on layer ``k`` (rasterised once, here). Only the
        stroke's pixels are visited, and those whose guard it changes."""
        idx = np.flatnonzero(stroke_mask(stroke, self.h, self.w))
        inc, exc = self.include[k].reshape(-1), self.exclude[k].reshape(-1)
        # an exclude stroke moves the guard only where it takes include pixels
        regard = stroke.mode == "include" or (inc[idx] & ~exc[idx]).any()
        (inc if stroke.mode == "include" else exc)[idx] = True
        if regard:
            g = self._guard(k)
            moved = np.flatnonzero(g.ravel() != self.guarded[k].ravel())
            self.guarded[k] = g
            if moved.size:
                idx = np.union1d(idx, moved)
        gua = self.guarded[k].reshape(-1)
        seeds = self._seeds[k].reshape(-1)
        old = seeds[idx]
        new = np.where(exc[idx] | gua[idx], -1.0, np.where(inc[idx], 1.0, 0.0)).astype(np.float32)
        seeds[idx] = new
        if self._pooled:
            cells = self._cells(idx)
            n = self.hc * self.wc
            dn = (new != 0).astype(np.float64) - (old != 0)
            self._n_held[:, k] += np.rint(np.bincount(cells, dn, n)).astype(np.int64)
            self._seed_sum[:, k] += np.rint(
                np.bincount(cells, (new - old).astype(np.float64), n)).astype(np.int64)
        seeded = self._seeded.reshape(-1)
        now = (self._seeds.reshape(self.n_layers, -1)[:, idx] != 0).any(axis=0)
        if (seeded[idx] & ~now).any():
            self._rep_stale = True               # the guard gave pixels back: recount
        elif self._pooled and not self._rep_stale:
            self._new_seeded.append(idx[now & ~seeded[idx]])
        seeded[idx] = now
        self._dirty.add(k)

    def set_strokes(self, k: int, strokes) -> None:
        """Replace layer ``k``'s strokes (undo, erase, reload)."""
        self.include[k] = False
        self.exclude[k] = False
        for s in strokes:
            stroke_mask(s, self.h, self.w, out=(self.include if s.mode == "include"
                                                else self.exclude)[k])
        self.guarded[k] = self._guard(k)
        s = self.include[k].astype(np.float32)
        s[self.exclude[k] | self.guarded[k]] = -1.0
        self._seeds[k] = s
        if self._pooled:
            flat = s.ravel()
            idx = np.flatnonzero(flat)
            cells = self._cells(idx)
            n = self.hc * self.wc
            self._n_held[:, k] = np.bincount(cells, minlength=n)
            self._seed_sum[:, k] = np.rint(np.bincount(cells, flat[idx].astype(np.float64), n))
        self._seeded = (self.include | self.exclude | self.guarded).any(axis=0)
        self._rep_stale = True
        self._dirty.add(k)

    # ------------------------------------------------------------ propagation
    def _refresh_representatives(self):
        """Bring :attr:`_rep` up to date: a full recount after a removal,
        else only the cells of the pixels seeded since (a cell's nearest
        seeded pixel can only move nearer as pixels are added)."""
        if self._rep_stale:
            self._rep = self._centre_rep.copy()
            self._rep_dist = np.full(self.hc * self.wc, np.inf)
            new = [np.flatnonzero(self._seeded)]
        else:
            new = self._new_seeded
        self._rep_stale, self._new_seeded = False, []
        for px in new:
            cells, nearest, dist, _ = nearest_seeded(px, self.h, self.w, self.hc, self.wc)
            cur = self._rep_dist[cells]
            take = (dist < cur) | ((dist == cur) & (nearest < self._rep[cells]))
            self._rep[cells[take]] = nearest[take]
            self._rep_dist[cells[take]] = dist[take]

    def _refresh_operator(self):
        """The work grid's representatives and the layers' held shares (each
        cell's unseeded share of pixels, and its seed sum over its pixel
        count, per layer), and the
        filter matrix and upsampling weights where a representative moved."""
        if not self._pooled:
            rep = np.arange(self.h * self.w)
            holding = pixel_holding(self._seeds)
        else:
            self._refresh_representatives()
            rep = self._rep
            count = self._count[:, None]
            holding = 1.0 - self._n_held / count, self._seed_sum / count
        if self._op_rep is not None and np.array_equal(rep, self._op_rep):
            return holding
        flat_guide = self.guide.reshape(self.h * self.w, -1)
        sigma_r = self.params["sigma_r"]
        if self._op_rep is None:
            moved = None
            self._gc = flat_guide[rep].astype(np.float64)
            self._modes, self._variance = self._gc, None
            if self._pooled:
                self._modes, self._variance = cell_modes(self.guide, self._gc, self.hc,
                                                             self.wc, sigma_r)
        else:
            moved = np.flatnonzero(rep != self._op_rep)
            self._gc[moved] = flat_guide[rep[moved]]
            if self._pooled:
                # a cell's mode depends on its own sample and pixels only
                a, b = moved[0] // self.wc, moved[-1] // self.wc + 1
                modes, variance = cell_modes(self.guide, self._gc, self.hc, self.wc,
                                                 sigma_r, cell_rows=(a, b))
                self._modes[a * self.wc:b * self.wc] = modes
                self._variance[a * self.wc:b * self.wc] = variance
        self._op_rep = rep.copy()
        if moved is None:
            self._build = work_operator_build(self._modes, self.hc, self.wc, sigma_r,
                                                  self.params["sigma_s"], self._variance)
            self._P, self._measure = self._build.operator(with_measure=True)
        else:
            # only the rows the moved cells enter are recomputed
            self._P, self._measure = update_work_operator(self._build, self._modes,
                                                              self._variance)
        # The other layers' previews were made with the previous matrix,
        # which differs in a few cells; they are kept (full() is exact).
        if self._upsampled():
            if self._taps is None or moved is None:
                self._taps = upsampling.upsampling_taps(self._gc, self._preview_guide,
                                                        self.hc, self.wc, sigma_r)
            else:
                upsampling.refresh_taps(self._taps, self._gc, self._preview_guide, moved)
        return holding

    def _upsampled(self):
        return self._pooled or self.preview_shape != (self.h, self.w)

    def _iterate(self, layers):
        free, pinned = self._refresh_operator()
        layers = sorted(set(layers) | self._dirty)
        if not layers:
            return []
        self._coarse[:, layers] = run_passes(self._P, pinned[:, layers].copy(), free[:, layers],
                                              pinned[:, layers], int(self.params["iterations"]),
                                              self._measure)
        return layers

    def update(self) -> np.ndarray:
        """Propagate the layers edited since the last call and return the
        preview selections of all layers, ``(K, h, w)`` bool at
        :attr:`preview_shape`."""
        layers = self._iterate(self._dirty)
        self._dirty = set()
        if layers:
            eps = self.params["epsilon"]
            if not self._upsampled():
                sel_ = self._coarse[:, layers].T.reshape(len(layers), self.h, self.w) > eps
            else:
                # bit for bit a joint bilateral upsampling, its weights kept
                sel_ = upsampling.upsample_binary(self._taps, self._coarse[:, layers], eps)
            seeds = self._seeds[layers][:, self._pr][:, :, self._pc]
            self._preview[layers] = np.where(seeds != 0, seeds > 0, sel_)
        return self._preview.copy()

    def full(self) -> np.ndarray:
        """Binary selections of all layers at the probe's resolution, with
        the extraction's engine (:func:`.engine.select`
        on the current seeds): what ``envydepth extract`` would select."""
        return select(self.guide, self._seeds, sigma_r=self.params["sigma_r"],
                      sigma_s=self.params["sigma_s"], iterations=int(self.params["iterations"]),
                      epsilon=self.params["epsilon"])
