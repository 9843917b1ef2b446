"""Which pixels each layer owns, and why: what the layer list shows; no Qt.

The partition gives a pixel to the first layer (in document order) whose
selection holds it. A layer with include strokes only propagates over
nearly the whole sphere (nothing stops it), so every later layer gets
nothing, however much it is painted. :func:`layer_ownership` counts, per
layer, the pixels it owns and its share of the probe's power (luminance
times solid angle), and words a warning when a layer owns nothing, when an
earlier layer takes most of what its include strokes touch (naming that
layer), or when a layer without exclude strokes swallows most of the
sphere ahead of later layers. :func:`hover_text` says, for one pixel, its
owner and each layer's selection value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..colour import luminance
from ..latlong import row_solid_angles

__all__ = ["LayerOwnership", "layer_ownership", "preview_weights", "hover_text",
           "TAKEN_SHARE", "SWALLOW_SHARE"]

#: An earlier layer owning more than this share of a layer's include pixels is named.
TAKEN_SHARE = 0.5
#: A layer without exclude strokes selecting more than this share of the sphere
#: (by solid angle) ahead of a later layer is warned about.
SWALLOW_SHARE = 0.9


@dataclass(frozen=True)
class LayerOwnership:
    """What one layer owns in the preview partition.

    Attributes
    ----------
    pixels : int
        Preview pixels it owns.
    power : float
        Its share of the probe's power (luminance x solid angle), 0..1.
    area : float
        Its share of the sphere (solid angle), 0..1.
    include : int
        Its include-stroke pixels (preview resolution).
    taken : int
        Of those, the pixels an earlier layer owns.
    taken_by : int or None
        The earlier layer owning most of them.
    warning : str or None
        Why it owns little or too much, and what to do; None when all is well.
    """

    pixels: int
    power: float
    area: float
    include: int = 0
    taken: int = 0
    taken_by: int | None = None
    warning: str | None = None


def _nearest(n_from: int, n_to: int) -> np.ndarray:
    return np.minimum(((np.arange(n_to) + 0.5) * n_from / n_to).astype(np.int64), n_from - 1)


def preview_weights(radiance, shape) -> tuple[np.ndarray, np.ndarray]:
    """Per preview pixel, the probe's power (luminance x solid angle, summed
    over the probe pixels it stands for) and its solid angle; both ``shape``.

    Probe pixel ``(r, c)`` goes to preview pixel ``(r h // H, c w // W)``, so
    the sums are the probe's own (not a sample of it)."""
    h, w = shape
    H, W = radiance.shape[:2]
    omega = row_solid_angles(H, W)
    lum = np.clip(luminance(np.asarray(radiance, dtype=np.float32)), 0.0, None)
    row_start = np.searchsorted(np.arange(H) * h // H, np.arange(h))
    col_start = np.searchsorted(np.arange(W) * w // W, np.arange(w))
    # the columns summed into preview columns, then the rows into preview rows
    by_col = np.add.reduceat(lum, col_start, axis=1)
    power = np.add.reduceat(by_col * omega[:, None], row_start, axis=0)
    area = np.add.reduceat(omega, row_start)[:, None] * np.diff(col_start, append=W)[None, :]
    return power.astype(np.float64), area


def layer_ownership(owner, selections, seeds, power, area, names) -> list[LayerOwnership]:
    """Per layer: pixels and power owned, and a warning where it is due.

    Parameters
    ----------
    owner : (h, w) ndarray of int
        Preview partition (-1: no layer).
    selections : (K, h, w) bool ndarray or None
        Each layer's preview selection (None: nothing painted yet).
    seeds : (K, h, w) ndarray or None
        Each layer's seeds at the preview resolution (+1 include, -1 exclude).
    power, area : (h, w) ndarray
        :func:`preview_weights`.
    names : sequence of str
        The layer names (for the warnings).

    Returns
    -------
    list of LayerOwnership
    """
    K = len(names)
    total_power = max(float(power.sum()), 1e-300)
    total_area = float(area.sum())
    # one pass over the partition for every layer's pixels, power and area
    idx = owner.ravel().astype(np.intp) + 1
    counts = np.bincount(idx, minlength=K + 1)
    powers = np.bincount(idx, power.ravel(), minlength=K + 1) / total_power
    areas = np.bincount(idx, area.ravel(), minlength=K + 1) / total_area
    # a preview row's pixels have one solid angle (when the probe's width is a
    # multiple of the preview's; else within one probe column of it)
    row_area = area.mean(axis=1)
    out = []
    for k in range(K):
        pixels = int(counts[k + 1])
        pw, ar = float(powers[k + 1]), float(areas[k + 1])
        flat = seeds[k].ravel() if seeds is not None else None
        inc = np.flatnonzero(flat > 0) if flat is not None else np.zeros(0, np.intp)
        has_exclude = flat is not None and bool((flat < 0).any())
        n_inc = int(inc.size)
        taken_owner = owner.ravel()[inc]
        earlier = taken_owner[(taken_owner >= 0) & (taken_owner < k)]
        taken = int(earlier.size)
        by = int(np.bincount(earlier).argmax()) if taken else None
        warning = None
        if n_inc == 0:
            warning = ("owns nothing: it has only exclude strokes; paint include strokes on its "
                       "surface") if has_exclude else "no strokes yet: paint include strokes on its surface"
        elif by is not None and taken > TAKEN_SHARE * n_inc:
            share = taken / n_inc
            what = "owns nothing:" if pixels == 0 else f"owns only {pixels:,} px:"
            warning = (f"{what} layer {names[by]!r}, earlier in the list, takes "
                       f"{'all' if taken == n_inc else f'{share:.0%}'} of what its include "
                       f"strokes touch (earlier layers win a pixel). Paint exclude strokes on "
                       f"{names[by]!r} over {names[k]!r} to stop {names[by]!r} there")
        elif pixels == 0:
            warning = "owns nothing: its selection is empty"
        if warning is None and selections is not None and k < K - 1 and not has_exclude:
            sel_area = float(np.count_nonzero(selections[k], axis=1) @ row_area) / total_area
            if sel_area > SWALLOW_SHARE:
                warning = (f"selects {sel_area:.0%} of the sphere: with include strokes only, "
                           "it spreads until something stops it, and later layers get only what "
                           "it leaves. Paint exclude strokes where it ends")
        out.append(LayerOwnership(pixels, pw, ar, n_inc, taken, by, warning))
    return out


def hover_text(owner, selections, values, seeds, names, row: int, col: int) -> str:
    """The owner of preview pixel ``(row, col)`` and each layer's selection
    value there (``values``: ``(K, hc, wc)`` propagated values on the work
    grid, read at the cell holding the pixel; ✓ where the layer's preview
    selection holds the pixel)."""
    if not names:
        return ""
    h, w = owner.shape
    k0 = int(owner[row, col])
    parts = [f"owner: {names[k0]!r}" if k0 >= 0 else "owner: none (the distant residual)"]
    for k, name in enumerate(names):
        if seeds is not None and seeds[k, row, col] != 0:
            parts.append(f"{name}: {'include' if seeds[k, row, col] > 0 else 'exclude'} stroke")
        elif values is not None and k < values.shape[0]:
            hc, wc = values.shape[1:]
            v = float(values[k, row * hc // h, col * wc // w])
            held = selections is not None and bool(selections[k, row, col])
            parts.append(f"{name}: {v:.3g}{' ✓' if held else ''}")
    return " · ".join(parts)
