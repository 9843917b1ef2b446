"""The synthetic street canyon: its geometry against closed forms, and the
edit propagation's behaviour at its sun."""

import numpy as np
import pytest

from envydepth_usd import synthetic
from envydepth_usd.annotations import parse_annotations
from envydepth_usd.latlong import pixel_directions, pixel_solid_angles
from envydepth_usd.pipeline import compute_selections
from envydepth_usd.selection import partition


@pytest.fixture(scope="module")
def canyon():
    return synthetic.canyon_probe(256)


def test_canyon_geometry_is_the_closed_form(canyon):
    h, w = canyon.surface.shape
    d = pixel_directions(h, w)
    scene = canyon.scene
    # facades: x = +-3 up to the roof, from z = -25 to 25
    for sid, x0 in [(3, 3.0), (5, -3.0)]:
        m = canyon.surface == sid
        t = x0 / d[..., 0][m]
        np.testing.assert_allclose(canyon.distance[m], t, rtol=1e-12)
        p = d[m] * t[:, None]
        assert (p[:, 1] <= scene.wall_top + 1e-9).all() and (np.abs(p[:, 2]) <= 25 + 1e-9).all()
    # every ray that meets x = +-3 below the roof within the street's length is on a facade
    with np.errstate(divide="ignore"):
        tx = np.where(d[..., 0] > 0, 3.0, -3.0) / d[..., 0]
    p = d * tx[..., None]
    ground_first = (d[..., 1] < 0) & (-1.6 / np.minimum(d[..., 1], -1e-12) < tx)
    on = (p[..., 1] <= 9.0) & (np.abs(p[..., 2]) <= 25) & ~ground_first
    np.testing.assert_array_equal(on, canyon.surface >= 2)
    # ground to the horizon, beyond the open ends too
    np.testing.assert_array_equal(canyon.surface == synthetic.FLOOR,
                                  (d[..., 1] < 0) & ~on)


def test_canyon_sun_holds_its_irradiance(canyon):
    """The rendered disk's energy is the disk's (radiance x solid angle)
    up to the halo's share under the same pixels."""
    h, w = canyon.surface.shape
    sun = canyon.scene.sun
    dom = pixel_solid_angles(h, w)
    got = (canyon.radiance[canyon.sun] * dom[canyon.sun][:, None]).sum(0)
    halo_share = (np.asarray(sun.halo_radiance) + 1.4) * dom[canyon.sun].sum()
    np.testing.assert_allclose(got, sun.irradiance(), rtol=0.02, atol=halo_share.max())
    assert canyon.sun.sum() >= 4 and canyon.halo.sum() > canyon.sun.sum()
    # the sun is the probe's brightest region by orders of magnitude
    assert canyon.radiance[canyon.sun].max() > 1e3 * canyon.radiance[canyon.surface == 3].max()


def test_propagation_carries_the_sunlit_facade_into_the_sun(canyon):
    """Plain edit propagation from strokes on the ground, the facades and
    the sky, none on the sun: the sunlit facade's layer takes the sun and
    its halo (the failure a guard must prevent)."""
    doc = parse_annotations(synthetic.canyon_annotation())
    seeds, sel = compute_selections(doc, canyon.radiance)
    assert not (seeds[:, canyon.sun | canyon.halo] != 0).any()      # no stroke on them
    owner = partition(sel)
    facade = [l.name for l in doc.layers].index("sunlit facade")
    assert (owner[canyon.sun] == facade).mean() > 0.9
    assert (owner[canyon.halo] == facade).mean() > 0.9
    # and the layers otherwise find their surfaces
    for name, sid in [("ground", synthetic.FLOOR), ("sunlit facade", 3), ("shaded facade", 5)]:
        k = [l.name for l in doc.layers].index(name)
        truth = canyon.surface == sid
        iou = ((owner == k) & truth).sum() / ((owner == k) | truth).sum()
        assert iou > 0.98, (name, iou)
