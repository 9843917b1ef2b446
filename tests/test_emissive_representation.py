"""The emissive representation at the probe centre: the probe's irradiance.

Truth: the same quadrature (``n x n`` rays a pixel) of the probe's own
lat-long radiance. The representation is traced by the brute-force tracer of
``tests/emissive_trace.py``: surfaces first, the dome behind. The dome's
invented pixels are zeroed for the test, so a ray slipping between faces
(a crack, a face missing, a wrong winding of coverage) shows as lost energy.
"""

import warnings

import numpy as np
import pytest
from emissive_trace import centre_irradiance

from envydepth_usd import synthetic
from envydepth_usd.annotations import parse_annotations
from envydepth_usd.emissive import EmissiveRepresentation, emissive_representation
from envydepth_usd.errors import EnvyDepthWarning
from envydepth_usd.pipeline import extract
from envydepth_usd.probe import probe_from_array

H, W = 64, 128


def normals(n=512, seed=0):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1)[:, None]


@pytest.fixture(scope="module")
def box():
    room = synthetic.box_room()
    rad, _, _ = room.render(H, W, supersample=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        rec = extract(parse_annotations(synthetic.room_annotation(room, window_distance=3.0)),
                      probe=probe_from_array(rad))
    return rec, emissive_representation(rec)


def holed(rep):
    dome = rep.dome.copy()
    dome[rep.filled] = 0.0
    return EmissiveRepresentation(rep.surfaces, dome, rep.filled)


def test_centre_irradiance_is_the_probes_for_512_normals(box):
    rec, rep = box
    assert rep.filled.mean() > 0.95           # the room: nearly every pixel is a surface's
    n = normals()
    E, E0 = centre_irradiance((holed(rep), rec.radiance), n, n=6)
    np.testing.assert_allclose(E, E0, rtol=1e-3)
    # bilinear filtering (a renderer's) blurs the texture by a pixel: still
    # within 2e-3 thanks to the dilation
    Eb, _ = centre_irradiance((holed(rep), rec.radiance), n, n=6, filtering="bilinear")
    np.testing.assert_allclose(Eb, E0, rtol=2e-3)


def test_the_dome_is_the_probe_where_no_surface_is(box):
    rec, rep = box
    np.testing.assert_array_equal(rep.dome[~rep.filled], rec.radiance[~rep.filled])
    union = np.zeros_like(rep.filled)
    for s in rep.surfaces:
        assert not (union & s.pixels).any()          # the layers partition the pixels
        union |= s.pixels
        np.testing.assert_array_equal(s.texture[s.pixels], rec.radiance[s.pixels])
    np.testing.assert_array_equal(union, rep.filled)
    assert rep.dome.dtype == np.float32 and (rep.dome >= 0).all()


@pytest.fixture(scope="module")
def canyon():
    """The street canyon (ground, two facades, a distant sky, the sun) and
    the same scene rendered without its facades: the sky behind them."""
    import dataclasses

    scene = synthetic.street_canyon()
    cp = synthetic.canyon_probe(128, scene)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        rec = extract(parse_annotations(synthetic.canyon_annotation()),
                      probe=probe_from_array(cp.radiance))
    behind, _, sid = dataclasses.replace(scene, wall_xz=np.zeros((0, 2))).render(128, 256, supersample=4)
    return rec, emissive_representation(rec), behind, sid


def test_the_filled_sky_is_the_sky_behind_the_facades(canyon):
    rec, rep, behind, sid = canyon
    assert len(rec.suns) == 1 and {s.name for s in rep.surfaces} == {
        "ground", "sunlit facade", "shaded facade"}
    sun = rec.suns[0].pixels
    # the dome keeps the probe outside the surfaces, the sun's fill at the sun
    keep = ~rep.filled & ~sun
    np.testing.assert_array_equal(rep.dome[keep], rec.radiance[keep])
    np.testing.assert_array_equal(rep.dome[sun], rec.suns[0].fill)
    score = rep.filled & (sid == synthetic.SKY) & ~sun
    y, yt = rep.dome[score].mean(-1), behind[score].mean(-1)
    assert score.sum() > 3000
    assert np.abs(y - yt).sum() / yt.sum() < 0.1
    # no black and no overshoot: within the known sky's range
    known = rec.radiance[~rep.filled & ~sun]
    assert (rep.dome[rep.filled].min(0) >= known.min(0) - 1e-6).all()
    assert (rep.dome[rep.filled].max(0) <= known.max(0) + 1e-6).all()


def test_the_filled_dome_is_continuous_at_the_holes_border(canyon):
    """Across the border between a filled pixel and a distant layer's
    pixel, the dome steps no more than the true sky steps at those pairs
    (the sky behind the facades against the probe's sky)."""
    rec, rep, behind, sid = canyon
    sky = [k for k, lr in enumerate(rec.layers) if lr.name == "sky"][0]
    distant = rec.owner == sky
    h, w = rep.filled.shape
    jumps, true = [], []
    for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        r, c = np.nonzero(rep.filled)
        rr, cc = r + dr, (c + dc) % w
        ok = (rr >= 0) & (rr < h)
        r, c, rr, cc = r[ok], c[ok], rr[ok], cc[ok]
        # pairs whose outside pixel is the sky layer's, its neighbour-of-
        # neighbour too (one pixel in from the surface's blurred edge)
        r2, c2 = np.clip(rr + dr, 0, h - 1), (cc + dc) % w
        edge = distant[rr, cc] & distant[r2, c2] & (sid[r, c] == synthetic.SKY)
        r, c, rr, cc = r[edge], c[edge], rr[edge], cc[edge]
        jumps.append(np.abs(rep.dome[r, c] - rep.dome[rr, cc]).mean(-1))
        true.append(np.abs(behind[r, c] - rec.radiance[rr, cc]).mean(-1))
    jumps, true = np.concatenate(jumps), np.concatenate(true)
    assert jumps.size > 200
    assert np.percentile(jumps, 99) <= 2.0 * np.percentile(true, 99)
    assert np.median(jumps) <= 2.0 * np.median(true) + 1e-3


def test_centre_irradiance_with_the_sun_is_the_probes(canyon):
    """Outdoors: the proxies, the filled dome (hidden from the centre) and
    the sun's DistantLight give the probe's irradiance for every normal
    whose horizon does not cut the sun's pixels (there the light's one
    direction differs from the pixels': ``sun.py``)."""
    rec, rep, _, _ = canyon
    (sun,) = rec.suns
    n = normals()
    E, E0 = centre_irradiance((holed(rep), rec.radiance), n, n=4)
    E = E + np.maximum(n @ sun.direction, 0.0)[:, None] * sun.irradiance[None, :]
    # the sun's pixels span a few pixels around its direction
    rows, cols = np.nonzero(sun.pixels)
    from envydepth_usd.latlong import pixel_directions

    d = pixel_directions(*sun.pixels.shape)[rows, cols]
    clear = np.all(np.sign(n @ d.T) == np.sign(n @ sun.direction)[:, None], axis=1)
    assert clear.sum() > 450
    np.testing.assert_allclose(E[clear], E0[clear], rtol=1e-3)


def test_a_source_without_its_pixels_leaves_the_dome_alone(canyon):
    """A DistantSource read back from a stage has no pixels nor fill: the
    dome is the one without that source (finite), not NaN."""
    from dataclasses import replace

    from envydepth_usd.reconstruction import DistantSource
    rec = canyon[0]
    bare = DistantSource(direction=np.array([0.0, 1.0, 0.0]), angle=0.5,
                         irradiance=np.ones(3))
    without = emissive_representation(replace(rec, suns=[]))
    again = emissive_representation(replace(rec, suns=[bare]))
    assert not without.filled.all()            # the sky: pixels the fill keeps
    assert np.isfinite(again.dome).all()
    np.testing.assert_array_equal(again.dome, without.dome)


def assert_same_representation(got, want):
    """Every array of two representations bit for bit (dtype included)."""
    def same(a, b, what):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape, what
        np.testing.assert_array_equal(a.view(np.uint8), b.view(np.uint8), err_msg=what)

    assert [s.name for s in got.surfaces] == [s.name for s in want.surfaces]
    for g, r in zip(got.surfaces, want.surfaces):
        assert g.lattice == r.lattice
        for f in ("points", "st", "face_vertex_counts", "face_vertex_indices", "pixels",
                  "texture"):
            same(getattr(g, f), getattr(r, f), f"{g.name}.{f}")
    same(got.dome, want.dome, "dome")
    same(got.filled, want.filled, "filled")


@pytest.mark.parametrize("case, lattice", [("box", None), ("box", 3), ("canyon", None)])
def test_the_representation_matches_the_reference(box, canyon, monkeypatch, case, lattice):
    """The compiled steps (cells, winding, dilation, fill) against the numpy
    and scipy steps they replaced (tests/reference_emissive.py), bit for
    bit: the box room (the walls an extrusion, every pixel a surface's) on
    its default lattice and on one that leaves a remainder, and the canyon
    (a sun, the fill reading the sky layer); the fill taken down two
    levels of its multiresolution solve."""
    import reference_emissive

    from envydepth_usd.emissive import fill

    rec = (box if case == "box" else canyon)[0]
    monkeypatch.setattr(fill, "DIRECT_MAX", 1500)
    monkeypatch.setattr(reference_emissive, "DIRECT_MAX", 1500)
    got = emissive_representation(rec, lattice=lattice)
    want = reference_emissive.reference_emissive_representation(rec, lattice=lattice)
    assert got.filled.sum() > 4 * 1500
    assert_same_representation(got, want)
