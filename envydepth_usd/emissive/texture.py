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

Of several layer pixels equally near, a ring pixel takes the one to its
left, then the one above (offsets in the image padded across the seam and
the poles: at column 0, a layer pixel in column ``W - 1`` wins over one in
column 1): the tie rule of scipy's exact
feature transform (``distance_transform_edt``), with which the textures
were first made (``tests/reference_emissive.py`` keeps that version; the
tests compare the two texel for texel). A compiled loop finds the rings
without a distance transform of the whole probe or a padded copy of its
radiance: only the mask is padded (across the seam and the poles), a
running count over the ``(2 dilation + 1)``-pixel square says which pixels
have a layer pixel near, and each of those tests the offsets of the disc
of radius ``dilation`` in the tie rule's order (:func:`disc_offsets`): the
first layer pixel met is the nearest. About 35 ms a layer at 4096x2048
(``benchmarks/README.md``, "The emissive representation's cost").
"""

from __future__ import annotations

import functools

import numba
import numpy as np

__all__ = ["DILATION", "layer_texture", "disc_offsets", "wrap_pad", "bilinear_lookup"]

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
    L = np.ascontiguousarray(radiance, dtype=np.float32)
    m = np.ascontiguousarray(pixels, dtype=bool)
    h, w = m.shape
    out = np.zeros((h, w, 3), dtype=np.float32)
    k = max(int(dilation), 0)
    # the mask alone padded across the seam and the poles (a byte a pixel)
    pm = wrap_pad(m, k)
    _dilate(L, m, pm, (pm.shape[0] - h) // 2, (pm.shape[1] - w) // 2, k, disc_offsets(k), out)
    return out


@functools.lru_cache(maxsize=8)
def disc_offsets(k: int) -> np.ndarray:
    """The offsets ``(dr, dc)`` of the disc of radius ``k`` but its centre,
    ``(n, 2)`` int64, nearest first; equally near, the smaller ``dc``
    first, then the smaller ``dr`` (the tie rule, module docstring)."""
    r = np.arange(-k, k + 1)
    dr, dc = (a.ravel() for a in np.meshgrid(r, r, indexing="ij"))
    d2 = dr * dr + dc * dc
    keep = (d2 > 0) & (d2 <= k * k)
    order = np.lexsort((dr[keep], dc[keep], d2[keep]))
    out = np.stack([dr[keep][order], dc[keep][order]], axis=1).astype(np.int64)
    out.flags.writeable = False
    return out


@numba.njit(cache=True, nogil=True)
def _dilate(L, m, pm, kh, kw, k, offsets, out):
    """``out`` (zeros) given ``L`` at the pixels ``m`` and, at the other
    pixels within ``k`` of one, the nearest one's (``offsets`` in order);
    ``pm`` is ``m`` padded by ``(kh, kw)`` (:func:`wrap_pad`)."""
    h, w = m.shape
    ph, pw = pm.shape
    half = w // 2
    # cnt[pc]: the layer pixels of padded column pc in rows r - k .. r + k
    cnt = np.zeros(pw, dtype=np.int64)
    for pr in range(max(kh - k, 0), min(kh + k + 1, ph)):
        for pc in range(pw):
            cnt[pc] += pm[pr, pc]
    for r in range(h):
        if r > 0:
            pa, ps = r + kh + k, r + kh - k - 1
            if pa < ph:
                for pc in range(pw):
                    cnt[pc] += pm[pa, pc]
            if ps >= 0:
                for pc in range(pw):
                    cnt[pc] -= pm[ps, pc]
        # run: the layer pixels in the square of side 2k + 1 around (r, c)
        run = 0
        for pc in range(max(kw - k, 0), min(kw + k + 1, pw)):
            run += cnt[pc]
        for c in range(w):
            if c > 0:
                pa, ps = c + kw + k, c + kw - k - 1
                if pa < pw:
                    run += cnt[pa]
                if ps >= 0:
                    run -= cnt[ps]
            if m[r, c]:
                out[r, c, 0] = L[r, c, 0]
                out[r, c, 1] = L[r, c, 1]
                out[r, c, 2] = L[r, c, 2]
                continue
            if run == 0:
                continue
            for i in range(offsets.shape[0]):
                pr = r + kh + offsets[i, 0]
                pc = c + kw + offsets[i, 1]
                if pr < 0 or pr >= ph or pc < 0 or pc >= pw or not pm[pr, pc]:
                    continue
                # the padded pixel's own: wrap_pad's rows beyond a pole are
                # the rows inside it, half way round
                sc = (pc - kw) % w
                if pr < kh:
                    sr = kh - 1 - pr
                    sc = (sc - half) % w
                elif pr >= kh + h:
                    sr = h - 1 - (pr - kh - h)
                    sc = (sc - half) % w
                else:
                    sr = pr - kh
                out[r, c, 0] = L[sr, sc, 0]
                out[r, c, 1] = L[sr, sc, 1]
                out[r, c, 2] = L[sr, sc, 2]
                break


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
