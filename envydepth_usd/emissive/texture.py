"""A layer's radiance texture: the probe's own radiance at its pixels.

The texture is probe-sized and lat-long (a mesh vertex's ``st`` is its
corner's lattice coordinate, :mod:`.representation`). At the layer's pixels
it holds the probe's radiance; a renderer's bilinear filter at a border
pixel also reads the texel beyond it, which would be black (or, in a shared
texture, another layer's radiance). So the texture is *dilated*: each of the
``dilation`` rings of pixels around the layer holds the radiance of its
nearest layer pixel (Euclidean in pixels, across the u seam and through the
poles), and the rest is black. Bilinear filtering then reads only the
layer's own radiance anywhere on its faces; mip-mapped filtering does too
up to mip level ``log2(dilation)``. ``tests/test_emissive_texture.py``
measures the bleed with and without dilation. At the probe centre of the
box room (128x64, 512 normals), bilinear reads give the probe's irradiance
within 3.5 % without dilation and 0.14 % with it (the rest: blending with
the layer's own neighbouring texels); nearest reads are exact either way.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

__all__ = ["DILATION", "layer_texture", "wrap_pad", "bilinear_lookup"]

#: Rings of texels beyond the layer's pixels that repeat its nearest pixel.
DILATION = 4


def wrap_pad(image: np.ndarray, k: int) -> np.ndarray:
    """``image`` (H, W, ...) padded by ``k`` pixels on every side with its
    lat-long neighbours: columns wrap across the u seam; the rows beyond a
    pole are the rows below (above) it, half way round and in reverse order."""
    h, w = image.shape[:2]
    if k == 0:
        return image.copy()
    k = min(k, h)
    top = np.roll(image[:k][::-1], w // 2, axis=1)
    bottom = np.roll(image[h - k:][::-1], w // 2, axis=1)
    tall = np.concatenate([top, image, bottom], axis=0)
    kw = min(k, w)
    return np.concatenate([tall[:, w - kw:], tall, tall[:, :kw]], axis=1)


def layer_texture(radiance: np.ndarray, pixels: np.ndarray, dilation: int = DILATION) -> np.ndarray:
    """The layer's texture (module docstring).

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
        The probe's radiance.
    pixels : (H, W) bool ndarray
        The pixels the layer's mesh covers.
    dilation : int
        Rings of pixels beyond ``pixels`` that repeat the nearest one.

    Returns
    -------
    (H, W, 3) float32 ndarray
    """
    L = np.asarray(radiance, dtype=np.float32)
    m = np.asarray(pixels, dtype=bool)
    h, w = m.shape
    out = np.zeros((h, w, 3), dtype=np.float32)
    out[m] = L[m]
    if dilation <= 0 or not m.any():
        return out
    k = int(dilation)
    pm = wrap_pad(m, k)
    pl = wrap_pad(out, k)
    dist, (ir, ic) = ndimage.distance_transform_edt(~pm, return_indices=True)
    ring = (dist > 0) & (dist <= k)
    grown = pl.copy()
    grown[ring] = pl[ir[ring], ic[ring]]
    kh, kw = min(k, h), min(k, w)
    return grown[kh:kh + h, kw:kw + w]


def bilinear_lookup(texture: np.ndarray, s, t) -> np.ndarray:
    """A renderer's bilinear texture read at ``(s, t)`` (USD's ``st``, origin
    at the lower-left), wrapping in ``s`` and clamping in ``t``; ``(..., 3)``."""
    h, w = texture.shape[:2]
    x = np.asarray(s, dtype=np.float64) * w - 0.5
    y = (1.0 - np.asarray(t, dtype=np.float64)) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    c0, c1 = x0 % w, (x0 + 1) % w
    r0, r1 = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
    return ((1 - fy) * ((1 - fx) * texture[r0, c0] + fx * texture[r0, c1])
            + fy * ((1 - fx) * texture[r1, c0] + fx * texture[r1, c1]))
