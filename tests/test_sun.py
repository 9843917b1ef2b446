"""Compact distant sources (sun.py): detection, measurement, exactness at the
probe centre, the small-disk error, and the pipeline's handling of them."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import ndimage

from envydepth_usd import sun
from envydepth_usd.annotations import parse_annotations
from envydepth_usd.colour import luminance
from envydepth_usd.errors import EnvyDepthWarning
from envydepth_usd.latlong import (great_circle_distance, pixel_directions, pixel_solid_angles,
                                   uv_to_direction)
from envydepth_usd.pipeline import compute_selections, extract
from envydepth_usd.probe import probe_from_array, read_probe
from envydepth_usd.selection import partition
from envydepth_usd.vpl import envmap_irradiance, vpl_irradiance

from conftest import blender_world

SKY = np.array([0.4, 0.6, 1.0])
GROUND = np.array([0.2, 0.15, 0.1])
SUN = np.array([5.0e4, 4.5e4, 3.5e4])


def disk_probe(h, w, direction, radius_deg, sun_rgb=SUN, ss=8):
    """A sky over a ground with a uniform disk of ``radius_deg`` toward
    ``direction``: each pixel's disk coverage from ``ss`` x ``ss`` samples of
    equal solid angle."""
    d = np.asarray(direction, dtype=np.float64)
    d /= np.linalg.norm(d)
    dirs = pixel_directions(h, w)
    L = np.where(dirs[..., 1:2] >= 0, SKY, GROUND).astype(np.float64)
    a = np.radians(radius_deg)
    near = great_circle_distance(dirs, d) < a + 4 * np.pi / h
    near[:2] |= d[1] > 0 and np.cos(a) < d[1] + 4 * np.pi / h        # a cap over the pole
    rows, cols = np.nonzero(near)
    off = (np.arange(ss) + 0.5) / ss
    du, dv = np.meshgrid(off, off)
    u = (cols[:, None] + du.ravel()[None]) / w
    # equal solid angle samples: uniform in cos(polar angle) within the row
    c0, c1 = np.cos(np.pi * rows / h)[:, None], np.cos(np.pi * (rows + 1) / h)[:, None]
    v = np.arccos(c0 + (c1 - c0) * dv.ravel()[None]) / np.pi
    cover = (uv_to_direction(u, v) @ d > np.cos(a)).mean(axis=1)
    L[rows, cols] = (1 - cover[:, None]) * L[rows, cols] + cover[:, None] * sun_rgb
    return L


def direction(az, el):
    return sun.direction_from_angles(az, el)


def fibonacci_normals(n=512):
    i = np.arange(n) + 0.5
    y = 1 - 2 * i / n
    r = np.sqrt(1 - y * y)
    phi = np.pi * (3 - np.sqrt(5)) * i
    return np.column_stack([r * np.cos(phi), y, r * np.sin(phi)])


# --------------------------------------------------------------------------
# the analytic disk

@pytest.mark.parametrize("az, el", [(30.0, 20.0), (180.0, 10.0), (-90.0, 45.0), (0.0, 89.0)],
                         ids=["plain", "seam", "mid", "pole"])
def test_a_uniform_disk_is_found_and_measured(az, el):
    h, w = 256, 512
    radius = 1.5
    L = disk_probe(h, w, direction(az, el), radius)
    found = sun.detect_sources(L)
    assert len(found) == 1
    s = found[0]
    assert np.degrees(great_circle_distance(s.direction, direction(az, el))) < 0.05
    assert s.angle == pytest.approx(2 * radius, rel=0.04)
    a = np.radians(radius)
    # a disk of radiance Ls over the sky S gives (Ls - S) pi sin^2 a at normal incidence
    np.testing.assert_allclose(s.irradiance, (SUN - SKY) * np.pi * np.sin(a) ** 2, rtol=5e-3)
    # the dome keeps the sky there: the fill of a constant ring is that constant
    np.testing.assert_allclose(s.fill, np.broadcast_to(SKY, s.fill.shape),
                               rtol=1e-6)
    assert 0.5 < s.power_share < 1.0


def test_one_hot_pixel_does_not_move_the_bulk_and_is_no_source():
    h, w = 512, 1024
    L = disk_probe(h, w, direction(0, 30), 2.0, sun_rgb=SKY)        # no disk
    y = luminance(L)
    before = sun.bulk_luminance(y)
    L[200, 100] = 2000 * SKY                    # a core, but 0.4 % of the power
    assert luminance(L[200, 100]) > sun.RULE.core_ratio * before
    assert sun.bulk_luminance(luminance(L)) == before
    assert sun.detect_sources(L) == []
    L[200, 100] = 20000 * SKY                   # 4 %: a source
    assert len(sun.detect_sources(L)) == 1


def test_a_region_across_the_seam_and_the_poles_is_one_component():
    m = np.zeros((16, 32), dtype=bool)
    m[5, 0] = m[6, 31] = True                   # diagonal neighbours across the seam
    m[0, 3] = m[0, 20] = True                   # both touch the north pole
    labels, n = sun.wrapped_labels(m)
    assert n == 2
    assert labels[5, 0] == labels[6, 31] != labels[0, 3] == labels[0, 20]


@pytest.mark.parametrize("az, el, angle", [(180.0, 0.0, 6.0), (20.0, 88.0, 8.0), (-60.0, -30.0, 0.01)])
def test_a_declared_cap_is_the_pixels_within_half_its_angle(az, el, angle):
    h, w = 64, 128
    d = direction(az, el)
    truth = great_circle_distance(pixel_directions(h, w), d) <= np.radians(angle) / 2
    got = sun.cap_mask(h, w, d, angle)
    extra = got & ~truth
    assert (got >= truth).all() and extra.sum() <= 1          # and the pixel holding d
    if truth.sum() == 0:
        assert got.sum() == 1


def test_the_fill_is_harmonic_and_within_the_ring():
    h, w = 64, 128
    rows, cols = np.mgrid[0:h, 0:w]
    L = np.stack([rows * 0.1 + 1.0, cols * 0.05 + 2.0, np.ones((h, w))], axis=-1)
    mask = (abs(rows - 30) < 4) & (abs(cols - 60) < 5)
    F = sun.harmonic_fill(L, mask)
    # a linear function is harmonic on the grid: the fill reproduces it
    assert F.shape == (mask.sum(), 3)
    np.testing.assert_allclose(F, L[mask], rtol=1e-9)
    # any ring: the fill stays within the ring's range (the maximum principle)
    R = np.random.default_rng(3).uniform(0.5, 2.0, (h, w, 3))
    R[mask] = 1e4                                   # what the region held does not matter
    ring = ndimage.binary_dilation(mask) & ~mask
    F = sun.harmonic_fill(R, mask)
    assert (F >= R[ring].min(axis=0) - 1e-12).all() and (F <= R[ring].max(axis=0) + 1e-12).all()


def test_at_most_max_sources_are_taken():
    L = np.asarray(read_probe(blender_world("night.exr")).radiance)
    assert len(sun.candidate_regions(L)) == 6
    few = sun.candidate_regions(L, sun.SunRule(max_sources=2))
    assert [m.sum() for m in few] == [m.sum() for m in sun.candidate_regions(L)[:2]]


def test_a_wide_softbox_is_not_compact():
    L = disk_probe(128, 256, direction(0, 30), 4.0)                # 8 degrees across
    assert sun.detect_sources(L) == []


# --------------------------------------------------------------------------
# the small-disk approximation

def test_the_small_disk_error_against_the_disk_pixels():
    radius = 2.2                                # near the largest compact source (5 degrees)
    h, w = 512, 1024
    d = direction(0.0, 30.0)
    L = disk_probe(h, w, d, radius)
    s = sun.detect_sources(L)[0]
    m = s.pixels
    taken = L[m] - s.fill
    dirs = pixel_directions(h, w)[m]
    dw = pixel_solid_angles(h, w)[m]
    t1 = np.cross(d, [0, 1, 0])
    t1 /= np.linalg.norm(t1)
    bound = sun.small_disk_error_bound(2 * radius)
    errors = []
    for delta in np.radians(np.linspace(-4, 4, 33)):    # normals around 90 degrees from d
        n = np.sin(delta) * s.direction + np.cos(delta) * t1
        brute = (taken * (dw * np.maximum(dirs @ n, 0))[:, None]).sum(axis=0)
        point = s.irradiance * max(float(s.direction @ n), 0.0)
        errors.append(np.abs(brute - point) / s.irradiance)
    errors = np.array(errors)
    assert errors.max() <= bound * 1.03
    assert errors[16].min() >= bound * 0.95      # at 90 degrees the bound is reached
    assert bound == pytest.approx(0.0081, abs=1e-4)
    assert sun.small_disk_error_bound(0.53) < 1e-3


# --------------------------------------------------------------------------
# real probes (blender-data; suns clipped near 32000, so no absolute energies)

EXPECTED = {"city": 1, "sunrise": 1, "sunset": 1, "forest": 1, "interior": 3, "night": 6,
            "courtyard": 0, "studio": 0}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_which_blender_probes_hold_compact_sources(name):
    L = read_probe(blender_world(f"{name}.exr")).radiance
    assert len(sun.candidate_regions(L)) == EXPECTED[name]


@pytest.mark.parametrize("name", ["city", "sunrise"])
def test_the_sun_of_a_real_probe(name):
    L = np.asarray(read_probe(blender_world(f"{name}.exr")).radiance, dtype=np.float64)
    h, w = L.shape[:2]
    dw = pixel_solid_angles(h, w)
    dirs = pixel_directions(h, w)
    y = luminance(L)
    # the bulk is the solid-angle-weighted median, as a sort finds it
    order = np.argsort(y, axis=None)
    cw = np.cumsum(dw.ravel()[order])
    assert sun.bulk_luminance(y) == pytest.approx(y.ravel()[order][np.searchsorted(cw, 0.5 * cw[-1])],
                                                  rel=1e-6)
    # independently: the brightest region's luminance centroid
    labels, n = ndimage.label(y > 1000 * np.median(y[dw > np.median(dw)]))     # a rough bulk
    power = ndimage.sum(y * dw, labels, np.arange(1, n + 1))
    region = labels == 1 + int(np.argmax(power))
    c = (y * dw)[region] @ dirs[region]
    found = sun.detect_sources(L)
    assert len(found) == 1
    s = found[0]
    assert np.degrees(great_circle_distance(s.direction, c / np.linalg.norm(c))) < 1.0
    # its energy is what left the pixels (to the spread's cosine, 1 - a^2 / 4)
    removed = ((L[s.pixels] - s.fill) * dw[s.pixels][:, None]).sum(axis=0)
    np.testing.assert_allclose(s.irradiance, removed, rtol=1e-2)
    np.testing.assert_allclose(s.irradiance, removed, rtol=1e-4)
    # and all but a little of the excess over the fill (the off-axis colour)
    excess = (np.maximum(L[s.pixels] - sun.harmonic_fill(L, s.pixels), 0)
              * dw[s.pixels][:, None]).sum(axis=0)
    assert luminance(s.irradiance) == pytest.approx(luminance(excess), rel=0.02)
    assert s.pixels.sum() < 200 and 0.2 < s.power_share < 0.7
    assert s.fill.shape == (s.pixels.sum(), 3) and (s.fill >= 0).all()


# --------------------------------------------------------------------------
# the pipeline

def _small(name, width=256):
    L = np.asarray(read_probe(blender_world(f"{name}.exr")).radiance, dtype=np.float64)
    f = L.shape[1] // width
    return L.reshape(L.shape[0] // f, f, width, f, 3).mean(axis=(1, 3))


def _street(doc_extra=None, version=1):
    """Ground, a facade and the sky; no stroke near the sun of city.exr
    (azimuth -36, elevation 48: u = 0.6, v = 0.23)."""
    doc = {"format": "envydepth-annotations", "version": version, "probe": "city.exr",
           "layers": [
               {"name": "ground", "primitive": {"type": "horizontal_plane", "height": -1.6},
                "strokes": [{"mode": "include", "radius_deg": 4,
                             "points": [[0.1, 0.85], [0.5, 0.9], [0.9, 0.85]]}]},
               {"name": "facade", "primitive": {"type": "vertical_plane", "distance": 6.0},
                "strokes": [{"mode": "include", "radius_deg": 3, "points": [[0.3, 0.45], [0.35, 0.5]]}]},
               {"name": "sky", "primitive": {"type": "distant"},
                "strokes": [{"mode": "include", "radius_deg": 4, "points": [[0.1, 0.1], [0.9, 0.1]]}]}]}
    if doc_extra is not None:
        doc["sun"] = doc_extra
        doc["version"] = 2
    return parse_annotations(doc)


def _extract(ann, L):
    """The extraction on a reduced probe; its selections are rough (rays that
    miss the ground are warned of), which these tests do not judge."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        return extract(ann, probe=probe_from_array(L), engine="fast")


def _cuts(suns, normals):
    """Normals whose horizon cuts a source's pixels."""
    out = np.zeros(len(normals), dtype=bool)
    for s in suns:
        h, w = s.pixels.shape
        cos = pixel_directions(h, w)[s.pixels] @ normals.T
        out |= (cos.min(axis=0) < 0) & (cos.max(axis=0) > 0)
    return out


def test_sun_dome_and_layers_keep_the_probe_irradiance_at_the_centre():
    L = _small("city")
    recon = _extract(_street(), L)
    assert len(recon.suns) == 1
    n = fibonacci_normals(512)
    keep = ~_cuts(recon.suns, n)
    assert keep.sum() >= 480
    truth = envmap_irradiance(recon.radiance, n)
    got = envmap_irradiance(recon.residual, n)
    for lr in recon.local_layers:
        got += vpl_irradiance(lr.vpls, np.zeros(3), n)
    for s in recon.suns:
        got += np.maximum(n @ s.direction, 0)[:, None] * s.irradiance[None]
    err = np.abs(got - truth) / truth
    assert err[keep].max() < 1e-4
    # the cut normals err by at most half the sun's irradiance times the sine
    # of its pixels' largest angle from its direction (sun.py)
    s = recon.suns[0]
    h, w = s.pixels.shape
    reach = great_circle_distance(pixel_directions(h, w)[s.pixels], s.direction).max()
    extra = np.abs(got - truth)[~keep] / s.irradiance
    assert extra.max() <= 0.5 * np.sin(reach) + 3e-4


def test_no_layer_owns_a_source_and_the_residual_holds_its_fill():
    L = _small("city")
    recon = _extract(_street(), L)
    s = recon.suns[0]
    assert s.origin == "detected"
    assert (recon.owner[s.pixels] == -1).all()
    for lr in recon.layers:
        assert not (lr.selection & s.pixels).any()
    np.testing.assert_array_equal(recon.residual[s.pixels], s.fill)
    from envydepth_usd.export import summary_line
    assert (f"1 distant source(s) as DistantLight ({100 * s.power_share:.1f} % of the power)"
            in summary_line(recon, 1.0))


def test_an_include_stroke_of_a_local_layer_keeps_a_source_local():
    L = _small("city")
    ann = _street()
    stroke = {"mode": "include", "radius_deg": 2, "points": [[0.6, 0.23]]}
    doc = ann.to_dict()
    doc["layers"][1]["strokes"].append(stroke)
    recon = _extract(parse_annotations(doc), L)
    assert recon.suns == []
    # a distant layer's stroke does not: the sun stays a distant source
    doc = ann.to_dict()
    doc["layers"][2]["strokes"].append(stroke)
    assert len(_extract(parse_annotations(doc), L).suns) == 1


def test_detection_off_gives_the_result_without_sources():
    L = _small("city").astype(np.float32)
    ann = _street({"detect": False})
    recon = _extract(ann, L)
    assert recon.suns == []
    _, selections = compute_selections(ann, recon.radiance, engine="fast")
    np.testing.assert_array_equal(recon.owner, partition(selections))
    expected = recon.radiance.copy()
    for lr in recon.local_layers:
        expected[lr.local] = 0
    np.testing.assert_array_equal(recon.residual, expected)


def test_declared_and_kept_sources():
    L = _small("city")
    az, el = sun.angles_of_direction(sun.detect_sources(L)[0].direction)
    # keep_local leaves the detected sun to the layers
    recon = _extract(_street({"keep_local": [{"azimuth": az + 1, "elevation": el}]}), L)
    assert recon.suns == []
    far = az + 1.5 * sun.KEEP_LOCAL_DEG / np.cos(np.radians(el))
    assert len(_extract(_street({"keep_local": [{"azimuth": far, "elevation": el}]}), L).suns) == 1
    # a declared source over the detected one replaces it
    recon = _extract(_street({"sources": [{"azimuth": az, "elevation": el, "angle": 4.0}]}), L)
    assert [s.origin for s in recon.suns] == ["sun.sources[0]"]
    # a source pinned by direction, detection off: a cap of the given angle
    recon = _extract(_street({"detect": False, "sources": [{"azimuth": az, "elevation": el,
                                                            "angle": 4.0}]}), L)
    assert [s.origin for s in recon.suns] == ["sun.sources[0]"]
    assert np.degrees(great_circle_distance(recon.suns[0].direction, direction(az, el))) < 0.5
    # and by strokes
    u = 0.5 - az / 360.0
    v = 0.5 - el / 180.0
    recon = _extract(_street({"detect": False, "sources": [{"strokes": [
        {"mode": "include", "radius_deg": 2.0, "points": [[u, v]]}]}]}), L)
    assert len(recon.suns) == 1
    assert np.degrees(great_circle_distance(recon.suns[0].direction, direction(az, el))) < 0.5


# --------------------------------------------------------------------------
# end to end: the street canyon with the sun beside a facade

def test_the_canyon_sun_is_a_distant_light_and_beats_plain_ibl_at_every_normal():
    """Strokes on the ground, both facades and the sky, none on the sun
    (synthetic.canyon_annotation): the sun becomes a DistantLight, no local
    layer holds any of its pixels, and at receivers 0.3-1.5 m from the probe
    the irradiance error is well below plain IBL's for each of 26 normals
    (the RMS over the receivers of the relative luminance error; truth: the
    scene rendered at each receiver). With detection and the brightness guard
    off the sun goes to the sunlit facade's layer and is worse than IBL (the
    failure this fixes)."""
    from envydepth_usd import synthetic

    canyon = synthetic.canyon_probe(256)
    doc = synthetic.canyon_annotation()
    recon = _extract(parse_annotations(doc), canyon.radiance)
    assert len(recon.suns) == 1
    s = recon.suns[0]
    assert np.degrees(great_circle_distance(s.direction, canyon.scene.sun.unit())) < 0.1
    np.testing.assert_allclose(s.irradiance, canyon.scene.sun.irradiance(), rtol=0.05)
    assert (s.pixels >= canyon.sun).all()                # every pixel of the disk
    for lr in recon.local_layers:
        assert not (lr.selection & canyon.sun).any(), lr.name
    # before: no sun detection and no brightness guard (selection/guard.py)
    old = _extract(parse_annotations({**doc, "version": 2, "sun": {"detect": False},
                                      "selection": {**doc["selection"], "guard_ratio": 1e30}}),
                   canyon.radiance)
    assert old.suns == [] and (old.owner[canyon.sun] >= 0).any()

    g = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                  if (i, j, k) != (0, 0, 0)], dtype=np.float64)
    n = g / np.linalg.norm(g, axis=1)[:, None]
    # receivers that see the sun (a metre toward +X the sunlit facade hides it)
    points = [(-0.3, 0, 0), (-1.5, 0, 0), (0.5, 0, 0), (0, 1.5, 0), (0, -1.0, 0), (0, 0, 1.0),
              (0, 0, -1.5), (-0.7, 0.7, 0.7)]
    y = np.array([0.2126, 0.7152, 0.0722])

    def local(r, x):
        e = envmap_irradiance(r.residual, n)
        for lr in r.local_layers:
            e += vpl_irradiance(lr.vpls, np.broadcast_to(x, n.shape), n)
        for src in r.suns:
            e += np.maximum(n @ src.direction, 0)[:, None] * src.irradiance[None]
        return e @ y

    ibl = envmap_irradiance(canyon.radiance, n) @ y
    errors = {"ours": [], "ibl": [], "old": []}
    for x in points:
        truth = canyon.scene.irradiance(np.array(x, dtype=np.float64), n, height=512) @ y
        errors["ours"].append(local(recon, x) / truth - 1)
        errors["old"].append(local(old, x) / truth - 1)
        errors["ibl"].append(ibl / truth - 1)
    rms = {k: np.sqrt(np.mean(np.square(v), axis=0)) for k, v in errors.items()}
    ratio = rms["ours"] / rms["ibl"]
    assert (ratio < 0.5).all(), np.round(ratio, 2)
    assert (rms["old"] > rms["ibl"]).sum() >= 5


def test_the_panel_preview_leaves_a_detected_source_to_no_layer():
    from envydepth_usd import synthetic
    from envydepth_usd.annotations import Stroke
    from envydepth_usd.ui.engine import PropagationEngine

    canyon = synthetic.canyon_probe(256)
    # the brightness guard off, to see the sun rule alone
    doc = synthetic.canyon_annotation()
    doc = {**doc, "version": 2, "selection": {**doc["selection"], "guard_ratio": 1e30}}
    ann = parse_annotations(doc)
    strokes = [lay.strokes for lay in ann.layers]
    engine = PropagationEngine(canyon.radiance, ann.selection.resolved(), preview_width=512)
    assert len(engine.detected_sources()) == 1
    owner = engine.owner(strokes)
    assert owner.shape == canyon.sun.shape
    assert (owner[canyon.sun] == -1).all()
    # the plain propagation would have given it to the sunlit facade
    _, sel = compute_selections(ann, canyon.radiance)
    assert (partition(sel)[canyon.sun] >= 0).any()
    # an include stroke on it: the layers decide again
    r, c = np.argwhere(canyon.sun)[0]
    on_sun = Stroke("include", 0.5, (((c + 0.5) / 512, (r + 0.5) / 256),))
    strokes[1] = strokes[1] + (on_sun,)
    assert (engine.owner(strokes)[canyon.sun] == 1).any()
