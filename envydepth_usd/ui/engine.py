"""What the panel recomputes after each edit; pure numpy, no Qt.

:class:`PropagationEngine` is the one interface the panel propagates
through. It keeps a :class:`~envydepth_usd.selection.SelectionSession` in step
with the layers' strokes (an appended stroke is added, anything else - undo,
erase, reorder - resets that layer's strokes; a change in the number of
layers starts a new session) and returns the preview partition. For the 3D
preview it runs the real extraction (:func:`~envydepth_usd.pipeline.extract`)
on the probe box-averaged to :data:`PREVIEW3D_WIDTH`, so the point cloud is
what ``envydepth extract`` builds, at a coarser pixel pitch; the selections
are the session's (the overlay's, sampled at the small probe's pixel
centres), not a second propagation: the 3D preview's extraction is then the
primitives and VPLs alone (the propagation was nine tenths of its time,
benchmarks/README.md), and the point cloud shows the overlay's selections.
The preview partition leaves out the compact distant sources the sun rule finds
(:mod:`~envydepth_usd.sun`) that no include stroke touches, as the extraction
does (it also reads the document's ``sun`` object and which layers are local;
the 3D preview runs it and is exact there).

Not thread-safe: one worker thread owns an engine.
"""

from __future__ import annotations

import threading
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import EnvyDepthWarning, InputError
from ..selection import partition
from ..selection import SelectionSession

__all__ = ["PropagationEngine", "PreviewResult", "Outline", "layer_outlines",
           "PREVIEW3D_WIDTH", "WARNINGS_LOCK"]

#: ``warnings.catch_warnings`` swaps process-wide state: the threads that
#: record the extraction's warnings take turns under this lock.
WARNINGS_LOCK = threading.Lock()

#: Width of the probe the 3D preview's extraction runs on.
PREVIEW3D_WIDTH = 256


@dataclass
class Outline:
    """A primitive's outline in 3D: ``(M, 3)`` points of one polyline."""

    layer: int
    points: np.ndarray


@dataclass
class PreviewResult:
    """One recomputation.

    Attributes
    ----------
    owner : (h, w) ndarray of int16
        Preview partition: index of the owning layer, -1 for none.
    points, point_layer, point_colour : ndarray
        The 3D preview's VPLs: ``(N, 3)`` positions, ``(N,)`` layer index and
        ``(N, 3)`` uint8 colour (the probe pixel tone mapped); None when the
        3D preview was not computed.
    outlines : list of Outline
    messages : list of str
        Warnings and errors of the 3D extraction (empty selections, missed
        rays, an extrusion without contact), for the status bar.
    seconds : dict
    selections, seeds : (K, h, w) ndarray or None
        Each layer's preview selection (bool) and seeds (+1 include, -1
        exclude) at the partition's resolution; None before any stroke.
    values : (K, hc, wc) ndarray or None
        Each layer's propagated value on the preview work grid.
    ownership : list of :class:`~.ownership.LayerOwnership`
        Per layer: pixels, power share, warning.
    sources : list of SourceMark or None
        The distant sources detected in the full probe and what the document
        makes of them (:mod:`.suns`), for the probe view.
    suns : list of DistantSource or None
        The 3D preview extraction's distant sources (its DistantLights).
    """

    owner: np.ndarray
    points: np.ndarray | None = None
    point_layer: np.ndarray | None = None
    point_colour: np.ndarray | None = None
    outlines: list = field(default_factory=list)
    messages: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    overlay: object = None           # the owner as a QImage, made by the worker
    selections: np.ndarray | None = None
    seeds: np.ndarray | None = None
    values: np.ndarray | None = None
    ownership: list = field(default_factory=list)
    sources: list | None = None
    suns: list | None = None


def _box(radiance, width):
    from .display import decimate
    return decimate(radiance, width)


def layer_outlines(recon) -> list[Outline]:
    """Outlines of each local layer's primitive over its VPLs: the bounding
    rectangle of a plane, the foot and top of an extrusion (per azimuth)."""
    out = []
    for k, lr in enumerate(recon.layers):
        p = lr.vpls.positions
        if not lr.is_local or len(p) < 3:
            continue
        t = lr.layer.primitive.type
        if t == "horizontal_plane":
            y = float(lr.layer.primitive.params["height"])
            x0, z0 = p[:, [0, 2]].min(0)
            x1, z1 = p[:, [0, 2]].max(0)
            out.append(Outline(k, np.array([[x0, y, z0], [x1, y, z0], [x1, y, z1],
                                            [x0, y, z1], [x0, y, z0]])))
        elif t == "vertical_plane":
            n = lr.vpls.normals.mean(0)
            n[1] = 0.0
            n /= max(np.linalg.norm(n), 1e-12)
            tan = np.cross([0.0, 1.0, 0.0], n)
            off = float((p @ n).mean())
            a, y = p @ tan, p[:, 1]
            corners = [(a.min(), y.min()), (a.max(), y.min()), (a.max(), y.max()),
                       (a.min(), y.max()), (a.min(), y.min())]
            out.append(Outline(k, np.array([off * n + s * tan + [0, yy, 0]
                                            for s, yy in corners])))
        else:   # extrusion: foot and top per azimuth bin
            az = np.arctan2(p[:, 0], p[:, 2])
            bins = np.floor((az + np.pi) / (2 * np.pi) * 48).astype(int)
            foot, top = [], []
            for b in np.unique(bins):
                q = p[bins == b]
                r = np.median(np.hypot(q[:, 0], q[:, 2]))
                a = np.arctan2(q[:, 0], q[:, 2]).mean()
                foot.append([r * np.sin(a), q[:, 1].min(), r * np.cos(a)])
                top.append([r * np.sin(a), q[:, 1].max(), r * np.cos(a)])
            out.append(Outline(k, np.array(foot)))
            out.append(Outline(k, np.array(top)))
    return out


class PropagationEngine:
    """Preview selections of one probe, kept in step with the strokes.

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
        The probe (working space).
    params : dict
        Resolved selection parameters.
    preview_width : int
        Width of the preview partition (at most the probe's).
    """

    def __init__(self, radiance, params: dict, preview_width: int = 800):
        self.radiance = radiance
        self.params = dict(params)
        self.preview_width = preview_width
        self._session: SelectionSession | None = None
        self._strokes: list[tuple] = []
        self._small = None
        self._small_display = None
        self._selections = None         # the session's last (K, h, w) selections
        self._regions = None
        self._measured = None

    def _sync(self, strokes_per_layer) -> SelectionSession:
        strokes_per_layer = [tuple(s) for s in strokes_per_layer]
        if self._session is None or self._session.n_layers != len(strokes_per_layer):
            self._session = SelectionSession(self.radiance, max(len(strokes_per_layer), 1),
                                             self.params, preview_width=self.preview_width)
            self._strokes = [()] * self._session.n_layers
        ses = self._session
        for k, new in enumerate(strokes_per_layer):
            old = self._strokes[k]
            if new == old:
                continue
            if len(new) == len(old) + 1 and new[:len(old)] == old:
                ses.add_stroke(k, new[-1])
            else:
                ses.set_strokes(k, new)
            self._strokes[k] = new
        return ses

    def owner(self, strokes_per_layer) -> np.ndarray:
        """Preview partition ``(h, w)`` int16 of the given strokes."""
        self._selections = None
        if not strokes_per_layer:
            h = self.preview_width // 2
            return np.full((h, self.preview_width), -1, dtype=np.int16)
        ses = self._sync(strokes_per_layer)
        self._selections = ses.update()
        owner = partition(self._selections, dtype=np.int16)
        taken = self.excluded(ses.include.any(axis=0))
        if taken is not None:           # every preview pixel that holds one of its pixels
            r, c = np.nonzero(taken)
            owner[r * owner.shape[0] // taken.shape[0], c * owner.shape[1] // taken.shape[1]] = -1
        return owner

    def detected_sources(self) -> list:
        """The extents (``(H, W)`` bool) of the compact distant sources the
        sun rule finds in the probe (computed once)."""
        if self._regions is None:
            from ..sun import candidate_regions
            self._regions = candidate_regions(self.radiance)
        return self._regions

    def excluded(self, include) -> np.ndarray | None:
        """The detected sources' pixels that no pixel of ``include`` (``(H, W)``
        bool, every layer's include strokes) touches, or None."""
        out = None
        for m in self.detected_sources():
            if not (m & include).any():
                out = m.copy() if out is None else out | m
        return out

    def small_probe(self):
        if self._small is None:
            from ..probe import probe_from_array
            from .display import display_image
            small = _box(self.radiance, PREVIEW3D_WIDTH)
            self._small = probe_from_array(small)
            self._small_display = display_image(small)
        return self._small

    def _small_selections(self, n_layers: int):
        """The session's last selections at the small probe's size (nearest
        pixel centre), or None (no session, or other layers: extract anew)."""
        sel = self._selections
        if sel is None or sel.shape[0] != n_layers:
            return None
        h, w = np.asarray(self._small.radiance).shape[:2]
        rows = ((np.arange(h) + 0.5) * sel.shape[1] / h).astype(np.intp)
        cols = ((np.arange(w) + 0.5) * sel.shape[2] / w).astype(np.intp)
        return sel[:, rows[:, None], cols[None, :]]

    def measured_sources(self):
        """The detected sources measured (:func:`.suns.detect`, once), for
        the probe view's marks."""
        if self._measured is None:
            from .suns import detect
            self._measured = detect(self.radiance, self.detected_sources())
        return self._measured

    def preview(self, strokes_per_layer) -> PreviewResult:
        """The preview partition (quick: what the overlay shows)."""
        t0 = time.perf_counter()
        self._selections = None
        res = PreviewResult(owner=self.owner(strokes_per_layer))
        res.seconds["selection"] = time.perf_counter() - t0
        return res

    def _preview_seeds(self) -> np.ndarray:
        """The session's seeds at the preview resolution, each layer's kept
        while its strokes are (a stroke changes one layer)."""
        ses = self._session
        cache = getattr(self, "_seed_cache", None)
        if cache is None or cache[0] is not ses:
            cache = self._seed_cache = (ses, {})
        out = np.empty((ses.n_layers,) + ses.preview_shape, np.float32)
        for k in range(ses.n_layers):
            strokes = self._strokes[k]
            hit = cache[1].get(k)
            if hit is None or hit[0] != strokes:
                hit = cache[1][k] = (strokes, ses.preview_seeds(k))
            out[k] = hit[1]
        return out

    def describe(self, res: PreviewResult, names) -> PreviewResult:
        """Add what the layer list and the hover read to ``res`` (of the
        last :meth:`preview`): selections, seeds, work-grid values and each
        layer's ownership (:func:`~.ownership.layer_ownership`)."""
        from .ownership import layer_ownership, preview_weights
        if self._selections is not None:
            res.selections = self._selections
            res.seeds = self._preview_seeds()
            res.values = self._session.work_values()
        key = res.owner.shape
        if getattr(self, "_weights_key", None) != key:
            self._weights = preview_weights(self.radiance, key)
            self._weights_key = key
        res.ownership = layer_ownership(res.owner, res.selections, res.seeds, *self._weights,
                                        names)
        return res

    def preview3d(self, annotations, res: PreviewResult) -> PreviewResult:
        """Add the 3D preview (the extraction on the small probe) to ``res``."""
        t0 = time.perf_counter()
        if annotations is not None and annotations.layers:
            self._preview3d(annotations, res)
        t1 = time.perf_counter()
        from .suns import source_marks
        res.sources = source_marks(annotations, self.measured_sources())
        res.seconds["sources"] = time.perf_counter() - t1
        res.seconds["preview3d"] = time.perf_counter() - t0
        return res

    def _preview3d(self, annotations, res: PreviewResult) -> None:
        from ..pipeline import extract
        probe = self.small_probe()
        selections = self._small_selections(len(annotations.layers))
        with WARNINGS_LOCK, warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", EnvyDepthWarning)
            try:
                recon = extract(annotations, probe=probe, selections=selections)
            except InputError as e:
                res.messages.append(str(e))
                return
        res.messages += [str(w.message) for w in caught if issubclass(w.category, EnvyDepthWarning)]
        pts, lay, col = [], [], []
        disp = self._small_display
        for k, lr in enumerate(recon.layers):
            if len(lr.vpls):
                pts.append(lr.vpls.positions)
                lay.append(np.full(len(lr.vpls), k, dtype=np.int16))
                r, c = lr.vpls.pixels[:, 0], lr.vpls.pixels[:, 1]
                col.append(disp[r, c])
        if pts:
            res.points = np.concatenate(pts).astype(np.float32)
            res.point_layer = np.concatenate(lay)
            res.point_colour = np.concatenate(col)
        else:
            res.points = np.zeros((0, 3), np.float32)
            res.point_layer = np.zeros(0, np.int16)
            res.point_colour = np.zeros((0, 3), np.uint8)
        res.outlines = layer_outlines(recon)
        res.suns = list(recon.suns)
