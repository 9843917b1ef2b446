"""Incremental edit propagation: the engine behind an interactive panel.

A :class:`SelectionSession` keeps everything about one probe that does not
change while the artist paints: the range encoding, a preview work grid, its
filter matrix and each layer's solution. A new stroke re-rasterises only
that stroke, rebuilds the filter matrix only if the stroke moved a work-grid
cell's representative pixel (see :func:`selection._coarse_samples`), iterates
only the layer that changed (the others keep their solution until
:meth:`~SelectionSession.full`), and upsamples it to a *preview* resolution
(what the panel shows).

The preview grid's pitch is one spatial standard deviation
(:data:`PREVIEW_PITCH_RATIO`), coarser than the extraction's, so a stroke
updates in well under 100 ms at 1600x800; its agreement with the full
result is measured (``tests/test_session.py``, ``benchmarks/bench_selection.py``).
:meth:`SelectionSession.full` gives the full-resolution selections, the same
as :func:`~envydepth_usd.selection.propagate` (what ``envydepth extract``
computes).

Pure numpy/scipy; no Qt.
"""

from __future__ import annotations

import numpy as np

from . import selection as sel
from .annotations import SELECTION_DEFAULTS, Stroke
from .strokes import stroke_mask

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
        ``sigma_r``, ``sigma_s``, ``iterations``, ``epsilon`` (defaults:
        :data:`~envydepth_usd.annotations.SELECTION_DEFAULTS`).
    preview_width : int, optional
        Width of the preview selections :meth:`update` returns (default:
        the probe's width, at most 800).
    """

    def __init__(self, radiance, n_layers: int, params: dict | None = None,
                 preview_width: int | None = None):
        p = dict(SELECTION_DEFAULTS)
        p.update(params or {})
        self.params = p
        self.guide = sel.range_guide(radiance)
        self.h, self.w = self.guide.shape[:2]
        std = np.sqrt(p["sigma_s"] / 2.0)
        self.hc, self.wc = sel.work_shape(self.h, self.w, p["sigma_s"],
                                          int(np.ceil(PREVIEW_PITCH_RATIO * np.pi / std)))
        pw = min(self.w, preview_width or 800)
        pw -= pw % 2
        self.preview_shape = (pw // 2, pw)
        self._pr = _nearest_indices(self.h, pw // 2)
        self._pc = _nearest_indices(self.w, pw)
        self._preview_guide = self.guide[self._pr][:, self._pc]
        self.include = np.zeros((n_layers, self.h, self.w), dtype=bool)
        self.exclude = np.zeros((n_layers, self.h, self.w), dtype=bool)
        self._seeds = np.zeros((n_layers, self.h, self.w), dtype=np.float32)
        self._coarse = np.zeros((self.hc * self.wc, n_layers))
        self._rep = None
        self._gc = None
        self._P = None
        self._dirty = set(range(n_layers))
        self._preview = np.zeros((n_layers,) + self.preview_shape, dtype=bool)

    # ------------------------------------------------------------------ edits
    @property
    def n_layers(self) -> int:
        return self.include.shape[0]

    def seeds(self, k=None) -> np.ndarray:
        """Seeds (eq. 6) of layer ``k`` (or all layers): exclude wins."""
        return (self._seeds if k is None else self._seeds[k]).copy()

    def _refresh_seeds(self, k):
        s = self.include[k].astype(np.float32)
        s[self.exclude[k]] = -1.0
        self._seeds[k] = s

    def add_stroke(self, k: int, stroke: Stroke) -> None:
        """Paint one stroke on layer ``k`` (rasterised once, here)."""
        m = stroke_mask(stroke, self.h, self.w)
        (self.include if stroke.mode == "include" else self.exclude)[k] |= m
        self._refresh_seeds(k)
        self._dirty.add(k)

    def set_strokes(self, k: int, strokes) -> None:
        """Replace layer ``k``'s strokes (undo, erase, reload)."""
        self.include[k] = False
        self.exclude[k] = False
        for s in strokes:
            m = stroke_mask(s, self.h, self.w)
            (self.include if s.mode == "include" else self.exclude)[k] |= m
        self._refresh_seeds(k)
        self._dirty.add(k)

    # ------------------------------------------------------------ propagation
    def _refresh_operator(self):
        seeds = self._seeds
        if (self.hc, self.wc) == (self.h, self.w):
            rep = np.arange(self.h * self.w)
            holding = sel._pixel_holding(seeds)
        else:
            rep, *holding = sel._coarse_samples(seeds, self.hc, self.wc)
        if self._rep is None or not np.array_equal(rep, self._rep):
            self._rep = rep
            self._gc = self.guide.reshape(self.h * self.w, -1)[rep].astype(np.float64)
            modes, variance = self._gc, None
            if (self.hc, self.wc) != (self.h, self.w):
                modes, variance = sel.cell_modes(self.guide, self._gc, self.hc, self.wc,
                                                 self.params["sigma_r"])
            self._P, self._measure = sel.work_operator(
                modes, self.hc, self.wc, self.params["sigma_r"], self.params["sigma_s"],
                variance, with_measure=True)
            # The other layers' previews were made with the previous matrix,
            # which differs in a few cells; they are kept (full() is exact).
        return holding

    def _iterate(self, layers):
        free, pinned = self._refresh_operator()
        layers = sorted(set(layers) | self._dirty)
        if not layers:
            return []
        self._coarse[:, layers] = sel._passes(self._P, pinned[:, layers].copy(), free[:, layers],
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
            if (self.hc, self.wc) == (self.h, self.w) and self.preview_shape == (self.h, self.w):
                sel_ = self._coarse[:, layers].T.reshape(len(layers), self.h, self.w) > eps
            else:
                sel_ = sel._jbu(self._coarse[:, layers], self._gc, self._preview_guide,
                                self.hc, self.wc, self.params["sigma_r"], epsilon=eps,
                                binary=True)
            seeds = self._seeds[layers][:, self._pr][:, :, self._pc]
            self._preview[layers] = np.where(seeds != 0, seeds > 0, sel_)
        return self._preview.copy()

    def full(self) -> np.ndarray:
        """Binary selections of all layers at the probe's resolution, with
        the extraction's engine (:func:`~envydepth_usd.selection.propagate`
        on the current seeds): what ``envydepth extract`` would select."""
        return sel.select(self.guide, self._seeds, sigma_r=self.params["sigma_r"],
                          sigma_s=self.params["sigma_s"],
                          iterations=int(self.params["iterations"]),
                          epsilon=self.params["epsilon"])
