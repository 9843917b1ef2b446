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


@pytest.fixture(scope="module")
def unwelded(box):
    """The box room's meshes each on its own primitive (no weld)."""
    return emissive_representation(box[0], weld=None)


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


def corner_keys(s, h=H, w=W):
    """Each vertex's lattice corner ``r * (w + 1) + c`` from its st (the
    representation's convention), the u seam's column ``w`` as column 0 and
    a pole row's corners (its pole vertices) as one."""
    c = np.rint(s.st[:, 0] * w).astype(np.int64) % w
    r = np.rint((1.0 - s.st[:, 1]) * h).astype(np.int64)
    c[(r == 0) | (r == h)] = 0
    return r * (w + 1) + c


def shared_corners(rep):
    """The corners two or more surfaces' vertices sit at, found from the
    meshes alone."""
    keys = [np.unique(corner_keys(s)) for s in rep.surfaces]
    k, n = np.unique(np.concatenate(keys), return_counts=True)
    return k[n >= 2]


def on_primitives(rec, rep, keep):
    """The closed-form checks: ``keep(s)`` the vertices of surface ``s``
    that must lie on its primitive."""
    assert {s.name for s in rep.surfaces} == {"window", "lamp", "floor", "ceiling", "walls"}
    for name, y in (("floor", -1.5), ("ceiling", 1.3), ("lamp", 1.3)):
        s = surface(rep, name)
        np.testing.assert_allclose(s.points[keep(s), 1], y, rtol=0, atol=1e-12)
    win = next(lr for lr in rec.layers if lr.name == "window")
    m = np.asarray(win.geometry["plane_axis"])
    s = surface(rep, "window")
    np.testing.assert_allclose(s.points[keep(s)] @ m, 3.0, rtol=1e-12)
    # the walls: the box's x = +-2.5, z = +-3, to the accuracy of the foot
    # (the contact is found to a pixel row: 64 rows here)
    s = surface(rep, "walls")
    p = s.points[keep(s)]
    q = np.maximum(np.abs(p[:, 0]) / 2.5, np.abs(p[:, 2]) / 3.0)
    assert np.median(np.abs(q - 1)) < 0.04 and np.abs(q - 1).max() < 0.1
    # vertical edges: every wall vertex pair of a corner column shares x, z
    assert np.ptp(s.st[:, 0]) == pytest.approx(1.0)


def test_unwelded_vertices_lie_on_the_primitives(box, unwelded):
    on_primitives(box[0], unwelded, lambda s: slice(None))


def test_vertices_lie_on_the_primitives_but_at_welded_corners(box, unwelded):
    """Welded: on the primitive except at the lattice corners two layers
    share, where every layer's vertex is one point on the corner's ray, the
    nearest of the layers' own hits there (within their range)."""
    from envydepth_usd.latlong import uv_to_direction

    rec, rep = box
    shared = shared_corners(unwelded)
    assert shared.size > 2 * W              # floor-walls, walls-ceiling, the window, the lamp
    on_primitives(rec, rep, lambda s: ~np.isin(corner_keys(s), shared))
    # the layers' own distances at each shared corner, from the unwelded meshes
    own = {}
    for s in unwelded.surfaces:
        for k, t in zip(corner_keys(s), np.linalg.norm(s.points, axis=1)):
            own.setdefault(int(k), []).append(t)
    moved = 0
    for s, s0 in zip(rep.surfaces, unwelded.surfaces):
        np.testing.assert_array_equal(s.st, s0.st)              # the same vertices
        k = corner_keys(s)
        at = np.isin(k, shared)
        t = np.linalg.norm(s.points, axis=1)
        # on the corner's ray: the direction of its st (a pole: the pole)
        u, v = s.st[at, 0].astype(np.float64), 1.0 - s.st[at, 1].astype(np.float64)
        ray = uv_to_direction(u, v)
        ray[v < 1e-9] = (0, 1, 0)
        ray[v > 1 - 1e-9] = (0, -1, 0)
        np.testing.assert_allclose(s.points[at] / t[at, None], ray, atol=1e-6)
        lo = np.array([min(own[int(j)]) for j in k[at]])
        hi = np.array([max(own[int(j)]) for j in k[at]])
        np.testing.assert_allclose(t[at], lo, rtol=1e-12)         # the nearest
        assert (t[at] <= hi * (1 + 1e-12)).all()
        # elsewhere untouched
        np.testing.assert_array_equal(s.points[~at], s0.points[~at])
        moved += int((np.abs(s.points - s0.points).max(1) > 1e-9).sum())
    assert moved > W                        # the weld moved vertices: there were cracks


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


def test_hits_agree_with_the_vpls(box, unwelded):
    """A pixel centre's ray meets the mesh where the pixel's VPL is: exactly
    on the planes; on the extruded walls to the outline's sagitta over a
    cell (the foot points are found to a pixel row, so the outline through
    them is jagged: a per mille here, a few per cent at the room's corners).
    Welded, the same away from the shared corners; in a cell at one, no
    farther than on the layer's own primitive (the nearest hit)."""
    rec, rep = box
    d = pixel_directions(H, W)
    shared = shared_corners(unwelded)
    for lr in rec.local_layers:
        s = surface(unwelded, lr.name)
        r, c = lr.vpls.pixels.T
        inside = s.pixels[r, c]
        assert inside.mean() > 0.95, lr.name
        r, c = r[inside], c[inside]
        _, t, _ = Tracer([s], H, W).trace(d[r, c])
        err = np.abs(t - lr.vpls.distance[inside]) / lr.vpls.distance[inside]
        if lr.layer.primitive.type == "extrusion":
            assert np.median(err) < 2e-3 and err.max() < 0.05
        else:
            assert err.max() < 1e-12, lr.name
        _, tw, _ = Tracer([surface(rep, lr.name)], H, W).trace(d[r, c])
        corners = [(rr * (W + 1) + (cc % W)) for rr, cc in
                   ((r, c), (r, c + 1), (r + 1, c), (r + 1, c + 1))]
        for k, rr in zip(corners, (r, r, r + 1, r + 1)):
            k[(rr == 0) | (rr == H)] = rr[(rr == 0) | (rr == H)] * (W + 1)
        near = np.isin(np.stack(corners), shared).any(0)
        assert near.any() and not near.all(), lr.name
        np.testing.assert_allclose(tw[~near], t[~near], rtol=1e-12, err_msg=lr.name)
        assert (tw[near] <= t[near] * (1 + 1e-9)).all(), lr.name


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


@pytest.mark.parametrize("lattice", [1, 3, 4])
def test_cells_match_the_reference(box, lattice):
    """The compiled cell test against the summed-area tables it replaced
    (tests/reference_emissive.py), every layer of the box room, with holes
    punched into the VPL masks so that partly local cells occur in every
    layer, and lattices that leave a remainder (3) or not (4)."""
    from dataclasses import replace

    from reference_emissive import reference_layer_cells

    from envydepth_usd.emissive.mesh import layer_cells

    rec, _ = box
    by_name = {lr.name: lr for lr in rec.layers}
    holes = np.random.default_rng(lattice).random((H, W)) < 0.02
    for lr in rec.local_layers:
        ref = None
        if lr.layer.primitive.type == "extrusion":
            ref = by_name[lr.layer.primitive.params["reference"]].selection
        for local in (lr.local, lr.local & ~holes):
            lr2 = replace(lr, local=local)
            got = layer_cells(lr2, H, W, lattice, reference_selection=ref)
            want = reference_layer_cells(lr2, H, W, lattice, reference_selection=ref)
            assert 0 < got.cells.sum() < got.cells.size, lr.name
            for f in ("rows", "cols", "points", "cells", "pixels"):
                np.testing.assert_array_equal(getattr(got, f), getattr(want, f),
                                              err_msg=f"{lr.name}.{f}")
