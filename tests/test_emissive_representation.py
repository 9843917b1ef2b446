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
