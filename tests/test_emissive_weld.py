"""Welding the layers' meshes where they meet (``emissive/weld.py``).

The truths: a closed room whose every pixel a mesh covers lets no ray out
from anywhere inside once the meshes share their edges (traced with the
BVH, which knows nothing of the lattice); two hand-made horizontal layers
whose shared row's distances are closed forms.
"""

import warnings
from types import SimpleNamespace

import numpy as np
import pytest

from envydepth_usd import synthetic
from envydepth_usd.annotations import parse_annotations
from envydepth_usd.emissive import emissive_representation
from envydepth_usd.emissive.mesh import cells_mesh, layer_cells, layer_mesh
from envydepth_usd.emissive.weld import open_edges, weld_corners
from envydepth_usd.errors import EnvyDepthWarning
from envydepth_usd.latlong import pixel_directions
from envydepth_usd.pipeline import extract
from envydepth_usd.probe import probe_from_array

H, W = 64, 128


@pytest.fixture(scope="module")
def room():
    scene = synthetic.box_room()
    rad, _, _ = scene.render(H, W, supersample=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvyDepthWarning)
        rec = extract(parse_annotations(synthetic.room_annotation(scene, window_distance=3.0)),
                      probe=probe_from_array(rad))
    return rec, emissive_representation(rec), emissive_representation(rec, weld=None)


def escaping(rep, points, n=4000, seed=1):
    """How many of ``n`` random rays from each point meet no surface."""
    from envydepth_usd.bvh import build_bvh, closest_hit
    from envydepth_usd.proxy_light import triangulate
    tri = np.concatenate([s.points[triangulate(s.face_vertex_counts, s.face_vertex_indices)]
                          for s in rep.surfaces])
    bvh = build_bvh(tri)
    d = np.random.default_rng(seed).normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    out = 0
    for p in points:
        t, _, _ = closest_hit(bvh, np.broadcast_to(p, d.shape).copy(), d)
        out += int(np.isinf(t).sum())
    return out


def test_the_welded_room_is_closed_from_anywhere_inside(room):
    """Every pixel of the room is a mesh's; unwelded, the rays from points
    0.3-1 m off-centre escape through the cracks where the floor, walls and
    ceiling meet; welded, none does, and no edge is a single face's."""
    rec, rep, bare = room
    assert rep.filled.all()
    pts = np.array([[0.3, 0.0, 0.0], [-0.6, -0.5, 0.4], [0.5, 0.6, -0.8], [0.0, -1.0, 0.0]])
    assert escaping(bare, pts) > 20
    assert escaping(rep, pts) == 0
    assert open_edges(bare.surfaces) > W and open_edges(rep.surfaces) == 0


def test_the_centre_still_sees_every_pixel_once(room):
    """Seen from the centre the welded meshes cover what the unwelded do:
    the ray through each pixel centre meets the surface that covers it, and
    the shared corners only slid along their rays."""
    from envydepth_usd.bvh import build_bvh, closest_hit
    from envydepth_usd.proxy_light import triangulate
    _, rep, bare = room
    d = pixel_directions(H, W).reshape(-1, 3)
    for r in (rep, bare):
        tris, owner = [], []
        for k, s in enumerate(r.surfaces):
            f = triangulate(s.face_vertex_counts, s.face_vertex_indices)
            tris.append(s.points[f])
            owner.append(np.full(len(f), k))
        t, j, _ = closest_hit(build_bvh(np.concatenate(tris)), np.zeros((len(d), 3)), d)
        got = np.concatenate(owner)[j].reshape(H, W)
        want = np.argmax(np.stack([s.pixels for s in r.surfaces]), axis=0)
        np.testing.assert_array_equal(got, want)
    for s, s0 in zip(rep.surfaces, bare.surfaces):
        cos = (s.points * s0.points).sum(1) / (np.linalg.norm(s.points, axis=1)
                                              * np.linalg.norm(s0.points, axis=1))
        np.testing.assert_allclose(cos, 1.0, atol=1e-12)


def plane(height, local):
    lay = SimpleNamespace(primitive=SimpleNamespace(type="horizontal_plane",
                                                    params={"height": height}, max_distance=None))
    return SimpleNamespace(layer=lay, local=local, geometry={})


def test_the_rules_on_a_step_in_the_floor():
    """A floor y = -1 under row 48 (round the nadir) and a ring y = -2 above
    it (round the u seam): the corners of row 48 are shared; nearest puts
    both layers' there on y = -1 (the ring's lower edge pulled up onto the
    floor's rim), farthest on y = -2; the other vertices stay on their plane."""
    rows = np.arange(H)[:, None] * np.ones((1, W))
    inner, ring = plane(-1.0, rows >= 48), plane(-2.0, (rows >= 40) & (rows < 48))
    cells = [layer_cells(lr, H, W) for lr in (inner, ring)]
    for rule, y in (("nearest", -1.0), ("farthest", -2.0)):
        welded, shared = weld_corners(cells, H, W, rule=rule)
        assert shared[48].all() and shared.sum() == W + 1
        for lr, c, h in zip((inner, ring), welded, (-1.0, -2.0)):
            m, m0 = cells_mesh(c, H, W), layer_mesh(lr, H, W)
            np.testing.assert_array_equal(m.st, m0.st)
            at = np.isclose(m.st[:, 1], 1.0 - 48 / H)
            assert at.sum() == W + 1                # the seam's column twice
            np.testing.assert_allclose(m.points[at, 1], y, rtol=1e-12)
            np.testing.assert_allclose(m.points[~at, 1], h, rtol=1e-12)
            np.testing.assert_array_equal(m.points[~at], m0.points[~at])
    # the input is left alone, and a layer alone is not welded
    assert np.allclose(cells[1].points[48][:, 1], -2.0)
    alone, shared = weld_corners(cells[:1], H, W)
    assert not shared.any() and alone[0] is cells[0]


def test_bad_weld_arguments():
    rows = np.arange(H)[:, None] * np.ones((1, W))
    a = layer_cells(plane(-1.0, rows >= 48), H, W)
    b = layer_cells(plane(-2.0, rows < 48), H, W, lattice=2)
    with pytest.raises(ValueError, match="rule"):
        weld_corners([a], H, W, rule="middle")
    with pytest.raises(ValueError, match="lattice"):
        weld_corners([a, b], H, W)
    assert weld_corners([], H, W)[0] == []


def test_layers_meeting_at_a_pole_share_it():
    """Two ceilings over the zenith, y = 1 on the image's left half and
    y = 2 on its right: the north pole is one corner for both (and the
    meridians between the halves, across the u seam too, are shared
    edges), nearest puts every pole vertex at (0, 1, 0)."""
    d = pixel_directions(H, W)
    cap = d[..., 1] > 0.7
    left = np.zeros((H, W), bool)
    left[:, : W // 2] = True
    lo, hi = plane(1.0, cap & left), plane(2.0, cap & ~left)
    welded, shared = weld_corners([layer_cells(lr, H, W) for lr in (lo, hi)], H, W)
    assert shared[0].all()
    rows = np.nonzero(cap.any(1))[0]
    assert shared[rows, 0].all() and shared[rows, W].all() and shared[rows, W // 2].all()
    for c in welded:
        m = cells_mesh(c, H, W)
        pole = m.st[:, 1] == 1.0
        assert pole.sum() == W // 2
        np.testing.assert_allclose(m.points[pole], [[0, 1, 0]] * (W // 2), atol=1e-12)
    # the right half's meridians at the halves' borders and its pole: pulled down onto y = 1
    m = cells_mesh(welded[1], H, W)
    edge = np.isclose(m.st[:, 0], 0.5) | np.isclose(m.st[:, 0], 1.0) | (m.st[:, 1] == 1.0)
    np.testing.assert_allclose(m.points[edge, 1], 1.0, rtol=1e-12)
    np.testing.assert_allclose(m.points[~edge, 1], 2.0, rtol=1e-12)


def test_open_edges_counts_the_edges_one_face_alone_has():
    """A lone quad has four open edges; two quads sharing an edge (here as
    two surfaces with their own copies of its end points) six; a closed
    tetrahedron none."""
    from types import SimpleNamespace as Surf
    quad = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    one = Surf(points=quad, face_vertex_counts=np.array([4]),
               face_vertex_indices=np.arange(4))
    other = Surf(points=quad + [1, 0, 0], face_vertex_counts=np.array([4]),
                 face_vertex_indices=np.arange(4))
    tet = Surf(points=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float),
               face_vertex_counts=np.full(4, 3),
               face_vertex_indices=np.array([0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3]))
    assert open_edges([one]) == 4
    assert open_edges([one, other]) == 6
    assert open_edges([tet]) == 0
    assert open_edges([]) == 0
