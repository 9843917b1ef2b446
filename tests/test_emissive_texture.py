"""The layers' radiance textures: dilation keeps filtering inside the layer."""

import numpy as np

from envydepth_usd.emissive.texture import bilinear_lookup, layer_texture, wrap_pad


def test_wrap_pad_is_the_sphere():
    h, w = 8, 16
    img = np.arange(h * w).reshape(h, w)
    p = wrap_pad(img, 2)
    assert p.shape == (h + 4, w + 4)
    np.testing.assert_array_equal(p[2:-2, 0:2], img[:, -2:])           # across the seam
    np.testing.assert_array_equal(p[2:-2, -2:], img[:, :2])
    np.testing.assert_array_equal(p[1, 2:-2], np.roll(img[0], w // 2))  # through the pole
    np.testing.assert_array_equal(p[0, 2:-2], np.roll(img[1], w // 2))
    np.testing.assert_array_equal(p[-1, 2:-2], np.roll(img[-2], w // 2))


def border_bleed(tex, pixels, radiance, n=8):
    """Mean relative error of bilinear reads over the layer's border pixels'
    cells (``n x n`` samples each)."""
    h, w = pixels.shape
    inner = pixels.copy()
    for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        inner &= np.roll(pixels, (dr, dc), axis=(0, 1))
    rows, cols = np.nonzero(pixels & ~inner)
    f = (np.arange(n) + 0.5) / n
    fr, fc = np.meshgrid(f, f)
    s = (cols[:, None] + fc.reshape(1, -1)) / w
    t = 1.0 - (rows[:, None] + fr.reshape(1, -1)) / h
    got = bilinear_lookup(tex, s, t).mean(axis=1)
    want = radiance[rows, cols]
    return np.mean(np.abs(got - want) / want)


def test_dilation_stops_black_from_bleeding_in():
    h, w = 32, 64
    # a smooth radiance (a few per cent across the layer) so that blending
    # with the layer's own neighbours is small and black is not
    rr, cc = np.mgrid[0:h, 0:w]
    rad = np.stack([2.0 + 0.01 * rr, 2.0 + 0.005 * cc, 1.0 + 0.0 * rr], -1).astype(np.float32)
    pixels = np.zeros((h, w), bool)
    pixels[10:20, 5:30] = True
    pixels[20:32, 60:64] = True                   # at the seam and the south pole
    pixels[20:32, 0:3] = True
    tex = layer_texture(rad, pixels)
    np.testing.assert_array_equal(tex[pixels], rad[pixels])
    bare = layer_texture(rad, pixels, dilation=0)
    assert (bare[~pixels] == 0).all()
    # without dilation a quarter of a border pixel's read is black; with it
    # only the layer's own neighbours blend in (under a per cent here)
    without, with_ = border_bleed(bare, pixels, rad), border_bleed(tex, pixels, rad)
    assert without > 0.1 and with_ < 0.01
    # the rings beyond the layer hold the layer's radiance, across the seam too
    ring = (tex.sum(-1) > 0) & ~pixels
    assert ring[:, 3:7].any() and ring[:, 56:60].any()
    values = {tuple(v) for v in rad[pixels]}
    assert all(tuple(v) in values for v in tex[ring])
    # through the pole: the pixels half way round at the bottom row are dilated
    assert (tex[31, 28:35].sum(-1) > 0).all() and (tex[0].sum(-1) == 0).all()


def test_disc_offsets_are_the_disc_nearest_first():
    from envydepth_usd.emissive.texture import disc_offsets

    o = disc_offsets(4)
    d2 = (o ** 2).sum(axis=1)
    # every offset of the disc but its centre, once (49 of the 9 x 9 square)
    assert len({tuple(x) for x in o}) == len(o) == 48
    assert d2.min() == 1 and d2.max() == 16
    # nearest first; equally near, the smaller column offset, then row
    keys = list(zip(d2, o[:, 1], o[:, 0]))
    assert keys == sorted(keys)
    assert [tuple(x) for x in o[:4]] == [(0, -1), (-1, 0), (1, 0), (0, 1)]


def test_the_dilation_matches_the_exact_feature_transform():
    """The compiled rings against scipy's exact Euclidean feature transform
    of the padded probe that they replaced (tests/reference_emissive.py),
    texel for texel: blocky masks (many equally near pixels: the tie rule)
    and scattered ones, at the seam and the poles, dilations 0 to 6. (A
    probe fewer rows high than the dilation is left out: the reference
    cropped its padding wrongly there.)"""
    from reference_emissive import reference_layer_texture

    rng = np.random.default_rng(7)
    ties = 0
    for trial in range(150):
        h, w = int(rng.integers(6, 40)), int(rng.integers(6, 80))
        rad = rng.random((h, w, 3)).astype(np.float32)
        if trial % 2:
            blocks = rng.random((5, 5)) < 0.4
            m = blocks[np.arange(h) * 5 // h][:, np.arange(w) * 5 // w]
        else:
            m = rng.random((h, w)) < rng.uniform(0.0, 0.3)
        k = int(rng.integers(0, 7)) if h >= 6 else 4
        got, want = layer_texture(rad, m, k), reference_layer_texture(rad, m, k)
        np.testing.assert_array_equal(got, want, err_msg=f"trial {trial}")
        ties += equally_near(m, k)
    assert ties > 500          # the tie rule is exercised, not only the nearest


def equally_near(m, k):
    """Pixels away from the image's edges (no wrap) with two or more layer
    pixels at the same least distance, at most ``k`` (brute force)."""
    h, w = m.shape
    fr, fc = np.nonzero(m)
    n = 0
    for r in range(k, h - k):
        for c in range(k, w - k):
            if m[r, c] or fr.size == 0:
                continue
            d2 = (fr - r) ** 2 + (fc - c) ** 2
            n += d2.min() <= k * k and (d2 == d2.min()).sum() > 1
    return n
