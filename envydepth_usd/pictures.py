"""Pictures a person would rather look at than read: the tone-mapped probe
with the partition overlaid, and a false-colour distance map.

Pure numpy on top of :mod:`.colour`; the images are uint8 ``(H, W, 3)``
arrays that :func:`~envydepth_usd.imagefile.write_png` writes.
"""

from __future__ import annotations

import numpy as np

from .colour import tonemapped_preview
from .latlong import pixel_solid_angles

__all__ = ["LAYER_COLOURS", "selection_overlay", "distance_map", "false_colour"]

#: Distinct overlay colours (sRGB 8-bit), one per layer in order.
LAYER_COLOURS = np.array([
    (230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48),
    (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212),
    (0, 128, 128), (220, 190, 255), (170, 110, 40), (255, 250, 200), (128, 0, 0),
], dtype=np.float64)


def selection_overlay(radiance, owner, local=None, alpha=0.45, exposure=0.0):
    """Tone-mapped probe with each layer's pixels tinted in its colour.

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
    owner : (H, W) int ndarray
        Layer index per pixel, -1 for none (see ``Reconstruction.owner``).
    local : (H, W) bool ndarray, optional
        Pixels that became VPLs; owned pixels outside it (distant layers,
        misses) are drawn hatched so the two can be told apart.
    """
    h, w = owner.shape
    base = tonemapped_preview(radiance, exposure=exposure,
                              solid_angle=pixel_solid_angles(h, w)).astype(np.float64)
    out = base.copy()
    owned = owner >= 0
    col = LAYER_COLOURS[np.mod(owner, len(LAYER_COLOURS))]
    a = np.where(owned, alpha, 0.0)[..., None]
    if local is not None:
        rr, cc = np.mgrid[0:h, 0:w]
        hatch = ((rr + cc) // max(2, w // 256)) % 4 == 0
        a = np.where((owned & ~local & ~hatch)[..., None], alpha * 0.4, a)
    out = out * (1 - a) + col * a
    # Outline the partition's boundaries.
    edge = np.zeros((h, w), dtype=bool)
    edge[:-1] |= owner[:-1] != owner[1:]
    edge[:, :-1] |= owner[:, :-1] != owner[:, 1:]
    edge[:, -1] |= owner[:, -1] != owner[:, 0]
    out[edge] = 255.0
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def false_colour(x):
    """Map values in [0, 1] to a perceptually ordered colour ramp
    (a five-stop approximation of viridis), uint8 (..., 3)."""
    stops = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98],
                      [253, 231, 37]], dtype=np.float64)
    x = np.clip(np.nan_to_num(np.asarray(x, dtype=np.float64), nan=0.0), 0.0, 1.0)
    pos = x * (len(stops) - 1)
    i = np.minimum(pos.astype(np.int64), len(stops) - 2)
    f = (pos - i)[..., None]
    return np.rint(stops[i] * (1 - f) + stops[i + 1] * f).astype(np.uint8)


def distance_map(distance, max_distance=None):
    """False-colour image of per-pixel hit distance (log scale, near = dark,
    far = bright); pixels without a distance (distant light) are black.

    Parameters
    ----------
    distance : (H, W) ndarray
        Metres; NaN or inf where a pixel stayed distant.
    """
    d = np.asarray(distance, dtype=np.float64)
    ok = np.isfinite(d) & (d > 0)
    out = np.zeros(d.shape + (3,), dtype=np.uint8)
    if not ok.any():
        return out
    lo = float(np.min(d[ok]))
    hi = float(max_distance or np.max(d[ok]))
    hi = max(hi, lo * 1.001)
    x = (np.log(np.clip(d, lo, hi)) - np.log(lo)) / (np.log(hi) - np.log(lo))
    out[ok] = false_colour(x[ok])
    return out


def reconstruction_distance(recon):
    """Per-pixel hit distance of a reconstruction, NaN where distant."""
    h, w = recon.owner.shape
    dist = np.full((h, w), np.nan)
    for lr in recon.layers:
        if len(lr.vpls):
            r, c = lr.vpls.pixels.T
            dist[r, c] = lr.vpls.distance
    return dist
