"""The emissive proxies' meshes against their primitives and the pixel lattice.

The truths: the primitives' closed forms (a floor is ``y = height``, a box
room's walls are ``x = +-2.5``, ``z = +-3``), the VPLs' own positions, and a
brute-force tracer from the probe centre (``tests/emissive_trace.py``) that
knows nothing of the lattice.
"""

import warnings

import numpy as np
import pytest
from emissive_trace import Tracer, triangles

from envydepth_usd import synthetic
from envydepth_usd.annotations import parse_annotations
from envydepth_usd.emissive import emissive_representation
from envydepth_usd.emissive.mesh import lattice_edges, layer_mesh
from envydepth_usd.errors import EnvyDepthWarning
from envydepth_usd.latlong import pixel_directions, uv_to_pixel
from envydepth_usd.pipeline import extract
from envydepth_usd.probe import probe_from_array

H, W = 64, 128


def run(room, doc, h=H, w=W):
    rad, _, _ = room.render(h, w, supersample=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        return extract(parse_annotations(doc), probe=probe_from_array(rad))


@pytest.fixture(scope="module")
def box():
    room = synthetic.box_room()
    rec = run(room, synthetic.room_annotation(room, window_distance=3.0))
    return rec, emissive_representation(rec)


def surface(rep, name):
    return next(s for s in rep.surfaces if s.name == name)


def face_normals(s):
    """Newell normals and centroids of every face."""
    starts = np.r_[0, np.cumsum(s.face_vertex_counts)[:-1]]
    n = np.zeros((s.face_vertex_counts.size, 3))
    cen = np.zeros_like(n)
    for k in range(4):
        f = s.face_vertex_counts > k
        i = s.face_vertex_indices[starts[f] + k]
        j = s.face_vertex_indices[starts[f] + (k + 1) % s.face_vertex_counts[f]]
        n[f] += np.cross(s.points[i], s.points[j])
        cen[f] += s.points[i] / s.face_vertex_counts[f][:, None]
    return n, cen


def test_vertices_lie_on_the_primitives(box):
    rec, rep = box
    assert {s.name for s in rep.surfaces} == {"window", "lamp", "floor", "ceiling", "walls"}
    np.testing.assert_allclose(surface(rep, "floor").points[:, 1], -1.5, rtol=0, atol=1e-12)
    np.testing.assert_allclose(surface(rep, "ceiling").points[:, 1], 1.3, rtol=0, atol=1e-12)
    np.testing.assert_allclose(surface(rep, "lamp").points[:, 1], 1.3, rtol=0, atol=1e-12)
    win = next(lr for lr in rec.layers if lr.name == "window")
    m = np.asarray(win.geometry["plane_axis"])
    np.testing.assert_allclose(surface(rep, "window").points @ m, 3.0, rtol=1e-12)
    # the walls: the box's x = +-2.5, z = +-3, to the accuracy of the foot
    # (the contact is found to a pixel row: 64 rows here)
    p = surface(rep, "walls").points
    q = np.maximum(np.abs(p[:, 0]) / 2.5, np.abs(p[:, 2]) / 3.0)
    assert np.median(np.abs(q - 1)) < 0.04 and np.abs(q - 1).max() < 0.1
    # vertical edges: every wall vertex pair of a corner column shares x, z
    assert np.ptp(surface(rep, "walls").st[:, 0]) == pytest.approx(1.0)


def test_pixel_centres_hit_their_own_face_and_texel(box):
    """From the centre, the ray through each covered pixel's centre meets
    the mesh, and the hit's interpolated st falls in that very pixel."""
    rec, rep = box
    d = pixel_directions(H, W)
    for s in rep.surfaces:
        rows, cols = np.nonzero(s.pixels)
        tr = Tracer([s], H, W)
        hit, _, st = tr.trace(d[rows, cols])
        assert (hit >= 0).all(), s.name
        r, c = uv_to_pixel(st[:, 0], 1.0 - st[:, 1], H, W)
        np.testing.assert_array_equal(r, rows, err_msg=s.name)
        np.testing.assert_array_equal(c, cols, err_msg=s.name)
        # and the uncovered pixels' rays miss this surface
        rows, cols = np.nonzero(~s.pixels)
        hit, _, _ = tr.trace(d[rows, cols])
        assert (hit < 0).mean() > 0.999, s.name


def test_hits_agree_with_the_vpls(box):
    """A pixel centre's ray meets the mesh where the pixel's VPL is: exactly
    on the planes; on the extruded walls to the outline's sagitta over a
    cell (the foot points are found to a pixel row, so the outline through
    them is jagged: a per mille here, a few per cent at the room's corners)."""
    rec, rep = box
    d = pixel_directions(H, W)
    for lr in rec.local_layers:
        s = surface(rep, lr.name)
        r, c = lr.vpls.pixels.T
        inside = s.pixels[r, c]
        assert inside.mean() > 0.95, lr.name
        _, t, _ = Tracer([s], H, W).trace(d[r[inside], c[inside]])
        err = np.abs(t - lr.vpls.distance[inside]) / lr.vpls.distance[inside]
        if lr.layer.primitive.type == "extrusion":
            assert np.median(err) < 2e-3 and err.max() < 0.05
        else:
            assert err.max() < 1e-12, lr.name


def test_faces_face_the_centre(box):
    _, rep = box
    for s in rep.surfaces:
        n, cen = face_normals(s)
        assert ((n * cen).sum(1) < 0).all(), s.name


def test_the_seam_and_the_poles(box):
    rec, rep = box
    floor = surface(rep, "floor")
    # the floor goes all the way round: corners at s = 0 and s = 1 are
    # separate vertices at the same points
    at0 = np.isclose(floor.st[:, 0], 0.0)
    at1 = np.isclose(floor.st[:, 0], 1.0)
    assert at0.sum() > 5 and at0.sum() == at1.sum()
    k0 = np.lexsort((floor.st[at0, 1],))
    k1 = np.lexsort((floor.st[at1, 1],))
    np.testing.assert_allclose(floor.points[at0][k0], floor.points[at1][k1], atol=1e-12)
    # no face's s spans more than a cell: nothing wraps across the seam
    tri = triangles(floor)
    s = floor.st[tri, 0]
    assert (np.ptp(s, axis=1) <= 1.0 / W + 1e-6).all()
    # the nadir: one triangle a column, apexed at (0, -1.5, 0), its pole
    # vertex at the middle of the pixel's s
    assert (floor.face_vertex_counts == 3).sum() == W
    pole = floor.st[:, 1] == 0.0
    assert pole.sum() == W
    np.testing.assert_allclose(floor.points[pole], [[0, -1.5, 0]] * W, atol=1e-12)
    np.testing.assert_allclose(np.sort(floor.st[pole, 0]), (np.arange(W) + 0.5) / W, rtol=1e-6)
    # the walls (vertical) stop short of the poles
    assert not surface(rep, "walls").pixels[[0, -1]].any()


def test_a_coarser_lattice_covers_whole_cells(box):
    rec, _ = box
    floor = next(lr for lr in rec.layers if lr.name == "floor")
    m4 = layer_mesh(floor, H, W, lattice=4)
    rows, cols = lattice_edges(H, 4), lattice_edges(W, 4)
    assert rows[-1] == H and cols[-1] == W
    # every covered 4x4 block is whole and local; no partly local block is covered
    blocks = m4.pixels.reshape(H // 4, 4, W // 4, 4)
    assert (blocks.all(axis=(1, 3)) == blocks.any(axis=(1, 3))).all()
    assert (floor.local | ~m4.pixels).all()
    assert m4.pixels.sum() > 0.8 * floor.local.sum()
    assert m4.n_faces == m4.pixels.sum() // 16
    # the ray through each covered pixel's centre still meets the mesh on the plane
    r, c = np.nonzero(m4.pixels)
    hit, t, _ = Tracer([m4], H, W).trace(pixel_directions(H, W)[r, c])
    assert (hit >= 0).all()
    np.testing.assert_allclose((pixel_directions(H, W)[r, c] * t[:, None])[:, 1], -1.5, atol=1e-9)


def test_a_pixel_whose_corner_misses_stays_in_the_dome():
    """A floor whose max_distance cuts it: the pixels at the limit, centre
    inside and a corner beyond, are VPLs but not in the mesh."""
    room = synthetic.box_room()
    doc = synthetic.room_annotation(room, window_distance=3.0)
    for lay in doc["layers"]:
        if lay["name"] == "floor":
            lay["primitive"]["max_distance"] = 2.5
    rec = run(room, doc)
    floor = next(lr for lr in rec.layers if lr.name == "floor")
    m = layer_mesh(floor, H, W)
    assert m.pixels.sum() < floor.local.sum()
    assert (floor.local | ~m.pixels).all()
    assert np.linalg.norm(m.points, axis=1).max() <= 2.5 + 1e-12


def test_the_default_lattice_bounds_the_cells():
    from envydepth_usd.emissive.mesh import MAX_CELLS, default_lattice

    assert [default_lattice(h, 2 * h) for h in (64, 512, 800, 1024, 2048)] == [1, 1, 2, 2, 4]
    def cells(h, k):
        return -(-h // k) * -(-2 * h // k)

    for h in (300, 800, 1500, 2048, 4096):
        L = default_lattice(h, 2 * h)
        assert cells(h, L) <= MAX_CELLS and (L == 1 or cells(h, L - 1) > MAX_CELLS)


def test_rays_across_each_pixel_read_its_texel(box):
    """Not only the centre: 6 x 6 rays across each pixel of the floor and
    the walls read that pixel's texel (the chords between a row's corners
    shift the row's boundary by a few thousandths of a pixel here)."""
    from emissive_trace import sample_directions

    from envydepth_usd.latlong import direction_to_uv

    _, rep = box
    d, _ = sample_directions(H, W, 6)
    d = d.reshape(-1, 3)
    r, c = uv_to_pixel(*direction_to_uv(d), H, W)
    for name in ("floor", "walls"):
        s = surface(rep, name)
        m = s.pixels[r, c]
        hit, _, st = Tracer([s], H, W).trace(d[m])
        rr, cc = uv_to_pixel(st[:, 0], 1.0 - st[:, 1], H, W)
        assert (hit >= 0).all()
        assert np.mean((rr != r[m]) | (cc != c[m])) < 1e-4, name


def test_a_wall_across_the_seam_and_a_ceiling_over_the_zenith():
    """Hand-made layers: a vertical plane z = -2 seen across the u seam (its
    pixels at both image edges) and a ceiling y = 1 over the north pole."""
    from types import SimpleNamespace

    from envydepth_usd.latlong import pixel_directions

    d = pixel_directions(H, W)
    wall = (d[..., 2] < -0.5) & (np.abs(d[..., 1]) < 0.5)
    assert wall[:, 0].any() and wall[:, -1].any()
    lay = SimpleNamespace(primitive=SimpleNamespace(type="vertical_plane", params={"distance": 2.0},
                                                    max_distance=None))
    lr = SimpleNamespace(layer=lay, local=wall, geometry={"plane_axis": [0.0, 0.0, -1.0],
                                                          "distance": 2.0})
    m = layer_mesh(lr, H, W)
    np.testing.assert_array_equal(m.pixels, wall)            # every corner hits
    np.testing.assert_allclose(m.points[:, 2], -2.0, rtol=1e-12)
    tri = triangles(m)
    assert (np.ptp(m.st[tri, 0], axis=1) <= 1.0 / W + 1e-6).all()
    assert np.isclose(m.st[:, 0], 1.0).any() and np.isclose(m.st[:, 0], 0.0).any()
    r, c = np.nonzero(wall)
    hit, _, st = Tracer([m], H, W).trace(d[r, c])
    assert (hit >= 0).all()
    np.testing.assert_array_equal(uv_to_pixel(st[:, 0], 1.0 - st[:, 1], H, W)[1], c)

    cap = d[..., 1] > 0.7
    lay = SimpleNamespace(primitive=SimpleNamespace(type="horizontal_plane", params={"height": 1.0},
                                                    max_distance=None))
    m = layer_mesh(SimpleNamespace(layer=lay, local=cap, geometry={}), H, W)
    np.testing.assert_array_equal(m.pixels, cap)
    assert (m.face_vertex_counts == 3).sum() == W                # the zenith's fan
    pole = m.st[:, 1] == 1.0
    np.testing.assert_allclose(m.points[pole], [[0, 1, 0]] * W, atol=1e-12)
    n, cen = face_normals(m)
    assert ((n * cen).sum(1) < 0).all()
