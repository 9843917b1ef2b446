"""The emissive representation's texture dilation, mesh cells and
harmonic fill as they were first written, frozen as the reference of
:func:`envydepth_usd.emissive.texture.layer_texture`,
:func:`envydepth_usd.emissive.mesh.layer_cells` and
:func:`envydepth_usd.emissive.fill.fill_dome` (``harmonic``).

The texture's rings come from scipy's exact Euclidean feature transform of
the whole probe padded across the seam and the poles (mask and radiance);
the cells from two cumulative sums of the whole probe's VPL mask, and an
extrusion's corners from its primitive met at every column of the lattice's
rows; the fill's pull and push steps over whole images and its band from
a feature transform of the whole padded hole. The product computes the
same by compiled loops over the layer's neighbourhood, its cells, the
hole's pixels and the band's neighbourhood (tests/test_emissive_texture.py,
test_emissive_mesh.py and test_emissive_fill.py compare the two;
benchmarks/bench_representation.py times them). Do not edit this copy to follow the product: it is the
yardstick.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy import ndimage

from envydepth_usd.emissive import EmissiveRepresentation, EmissiveSurface
from envydepth_usd.emissive.mesh import (LayerCells, LayerMesh, default_lattice, extrusion_outline,
                                         lattice_directions, lattice_edges)
from envydepth_usd.emissive.weld import weld_corners
from envydepth_usd.latlong import column_longitudes, grid_neighbours, uv_to_direction
from envydepth_usd.primitives import MIN_COSINE

__all__ = ["reference_layer_texture", "reference_corner_points", "reference_layer_cells",
           "reference_fill_dome", "reference_harmonic", "reference_seam_band",
           "reference_cells_mesh", "reference_emissive_representation"]


def _wrap_pad(image: np.ndarray, k: int) -> np.ndarray:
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


def reference_layer_texture(radiance: np.ndarray, pixels: np.ndarray, dilation: int = 4) -> np.ndarray:
    """The layer's texture, dilated through scipy's exact feature transform
    of the whole padded probe.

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
    pm = _wrap_pad(m, k)
    pl = _wrap_pad(out, k)
    dist, (ir, ic) = ndimage.distance_transform_edt(~pm, return_indices=True)
    ring = (dist > 0) & (dist <= k)
    grown = pl.copy()
    grown[ring] = pl[ir[ring], ic[ring]]
    kh, kw = min(k, h), min(k, w)
    return grown[kh:kh + h, kw:kw + w]


def _corner_directions(height, width, rows, cols):
    """Unit directions of the lattice corners ``(rows, cols)`` (``(R, C, 3)``),
    exact at the poles."""
    u = cols[None, :] / width
    v = rows[:, None] / height
    d = uv_to_direction(u, v)
    d[rows == 0] = (0.0, 1.0, 0.0)
    d[rows == height] = (0.0, -1.0, 0.0)
    return d


def _horizontal_plane(d, height, max_distance):
    dy = d[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = height / dy
    ok = (np.sign(dy) == np.sign(height)) & (np.abs(dy) >= MIN_COSINE)
    return np.where(ok, t, np.nan)


def _vertical_plane(d, axis, distance):
    dm = d @ np.asarray(axis, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = distance / dm
    return np.where(dm >= MIN_COSINE, t, np.nan)


def _extrusion(d, rho_centres, width):
    """Rays through corners (``(R, W + 1, 3)``) against the polygon through
    the column centres' foot points: corner column ``b`` lies between
    columns ``b - 1`` and ``b`` (cyclically)."""
    phi = column_longitudes(width)
    px, pz = rho_centres * np.sin(phi), rho_centres * np.cos(phi)
    b = np.arange(width + 1)
    lo, hi = (b - 1) % width, b % width
    ex, ez = px[hi] - px[lo], pz[hi] - pz[lo]
    phib = np.pi - 2.0 * np.pi * b / width
    ax, az = np.sin(phib), np.cos(phib)
    denom = ax * ez - az * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (px[lo] * ez - pz[lo] * ex) / denom
    s = np.where((np.abs(denom) > 1e-12) & (s > 0), s, np.nan)
    # the segment's normal, for the grazing test
    ln = np.hypot(ex, ez)
    with np.errstate(divide="ignore", invalid="ignore"):
        nx, nz = ez / ln, -ex / ln
    dxz = np.hypot(d[..., 0], d[..., 2])
    cos = np.abs(d[..., 0] * nx[None, :] + d[..., 2] * nz[None, :])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = s[None, :] / dxz
    ok = np.isfinite(t) & (dxz > 1e-9) & ~(cos < MIN_COSINE)
    return np.where(ok, t, np.nan)


def reference_corner_points(layer_result, height: int, width: int, lattice: int = 1,
                  reference_selection=None):
    """Where the rays through the lattice corners meet the layer's primitive.

    Parameters
    ----------
    layer_result : LayerResult
        A local layer of the reconstruction.
    height, width : int
        The probe's size.
    lattice : int
        Pixels per cell side.
    reference_selection : (H, W) bool ndarray, optional
        An extrusion's reference layer's selection (required for an extrusion).

    Returns
    -------
    rows, cols : ndarray of int
        The corners' pixel boundaries (:func:`lattice_edges`).
    points : (R, C, 3) ndarray
        The hits, NaN where the corner's ray misses.
    """
    rows, cols = lattice_edges(height, lattice), lattice_edges(width, lattice)
    d = lattice_directions(height, width, lattice)
    p = layer_result.layer.primitive
    if p.type == "horizontal_plane":
        t = _horizontal_plane(d, p.params["height"], p.max_distance)
    elif p.type == "vertical_plane":
        g = layer_result.geometry
        t = _vertical_plane(d, g["plane_axis"], g["distance"])
    elif p.type == "extrusion":
        if reference_selection is None:
            raise ValueError("an extrusion's mesh needs its reference's selection")
        rho = extrusion_outline(layer_result, reference_selection, height, width)
        full = (d if lattice == 1 else
                _corner_directions(height, width, rows, np.arange(width + 1)))
        t_all = _extrusion(full, rho, width)
        t = t_all[:, cols]
    else:
        raise ValueError(f"primitive {p.type!r} has no surface")
    if p.max_distance is not None:
        t = np.where(t > p.max_distance, np.nan, t)
    return rows, cols, d * t[..., None]


def reference_layer_cells(layer_result, height: int, width: int, lattice: int = 1,
                reference_selection=None):
    """The cells of one local layer's mesh and their corners' points, by
    summed-area tables of the whole probe (parameters and result as
    :func:`envydepth_usd.emissive.mesh.layer_cells`)."""
    lattice = int(lattice)
    if lattice < 1:
        raise ValueError(f"lattice must be >= 1, not {lattice}")
    rows, cols, pts = reference_corner_points(layer_result, height, width, lattice, reference_selection)
    local = np.asarray(layer_result.local, dtype=bool)
    # a cell is in when every pixel of it is local
    cum = np.zeros((height + 1, width + 1), dtype=np.int64)
    cum[1:, 1:] = np.cumsum(np.cumsum(local, axis=0), axis=1)
    count = (cum[rows[1:]][:, cols[1:]] - cum[rows[:-1]][:, cols[1:]]
             - cum[rows[1:]][:, cols[:-1]] + cum[rows[:-1]][:, cols[:-1]])
    area = np.diff(rows)[:, None] * np.diff(cols)[None, :]
    hit = np.isfinite(pts).all(axis=-1)
    cell = ((count == area) & hit[:-1, :-1] & hit[:-1, 1:] & hit[1:, :-1] & hit[1:, 1:])
    pixels = np.repeat(np.repeat(cell, np.diff(rows), axis=0), np.diff(cols), axis=1)
    return LayerCells(rows=rows, cols=cols, points=pts, cells=cell, pixels=pixels,
                      lattice=lattice)


def _down(values, weights):
    """One pull step: 2x2 blocks (an odd last row/column wraps or repeats)."""
    h, w = weights.shape
    if h % 2:
        values = np.concatenate([values, values[-1:]], axis=0)
        weights = np.concatenate([weights, weights[-1:]], axis=0)
    if w % 2:
        values = np.concatenate([values, values[:, :1]], axis=1)
        weights = np.concatenate([weights, weights[:, :1]], axis=1)
    H, W = weights.shape
    wv = (values * weights[..., None]).reshape(H // 2, 2, W // 2, 2, -1).sum(axis=(1, 3))
    ws = weights.reshape(H // 2, 2, W // 2, 2).sum(axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.where(ws[..., None] > 0, wv / np.maximum(ws, 1e-300)[..., None], 0.0)
    return v, np.minimum(ws, 1.0)


def _up(coarse, h, w):
    """Bilinear upsampling of a coarse level to ``(h, w)`` (centres aligned,
    wrapping in columns, through the poles in rows); separable, rows first."""
    ch, cw = coarse.shape[:2]
    p = _wrap_pad(coarse, 1)
    y = (np.arange(h) + 0.5) * ch / h + 0.5
    x = (np.arange(w) + 0.5) * cw / w + 0.5
    y0 = np.floor(y).astype(np.int64)
    x0 = np.floor(x).astype(np.int64)
    fy = (y - y0)[:, None, None]
    fx = (x - x0)[None, :, None]
    rows = (1 - fy) * p[y0] + fy * p[y0 + 1]
    return (1 - fx) * rows[:, x0] + fx * rows[:, x0 + 1]


#: The reference's direct-solve limit (fill.DIRECT_MAX when frozen).
DIRECT_MAX = 40_000


def _laplace_system(L, rows, cols, h, w):
    """The 5-point Laplace system on the hole pixels ``(rows, cols)``: the
    matrix (4 on the diagonal, -1 a hole neighbour) and the right-hand side
    (the sum of the known neighbours' radiance), ``(n, 3)``."""
    n = rows.size
    index = -np.ones((h, w), dtype=np.int64)
    index[rows, cols] = np.arange(n)
    a_r, a_c = [], []
    b = np.zeros((n, 3))
    for r, c in grid_neighbours(rows, cols, h, w):
        j = index[r, c]
        inside = j >= 0
        a_r.append(np.nonzero(inside)[0])
        a_c.append(j[inside])
        b[~inside] += L[r[~inside], c[~inside]]
    ii = np.concatenate(a_r)
    a = sp.csr_matrix((np.concatenate([-np.ones(ii.size), np.full(n, 4.0)]),
                       (np.concatenate([ii, np.arange(n)]),
                        np.concatenate(a_c + [np.arange(n)]))), shape=(n, n))
    return a, b


def _direct(L, m):
    """``L`` with the pixels ``m`` replaced by the harmonic fill from the
    pixels around them (a sparse LU solve)."""
    out = np.array(L, dtype=np.float64)
    h, w = m.shape
    rows, cols = np.nonzero(m)
    if rows.size == 0:
        return out
    a, b = _laplace_system(out, rows, cols, h, w)
    solve = spla.factorized(a.tocsc())
    for ch in range(3):
        out[rows, cols, ch] = solve(b[:, ch]) if np.any(b[:, ch]) else 0.0
    return out


def reference_harmonic(radiance: np.ndarray, hole: np.ndarray) -> np.ndarray:
    """The harmonic fill as it was: ``(H, W, 3)`` float64, equal to
    ``radiance`` outside ``hole``.

    A hole of up to :data:`DIRECT_MAX` pixels is solved exactly. A larger
    one is filled at half resolution (recursively), upsampled bilinearly,
    and its band of :func:`reference_seam_width` pixels along the border solved again
    at full resolution between the border and the upsampled rest: harmonic
    to the coarse level's resolution inside, exact at the border (where the
    border's detail is), in a few direct solves of bands.
    """
    L = np.asarray(radiance, dtype=np.float64)
    m = np.asarray(hole, dtype=bool)
    h, w = m.shape
    n = int(m.sum())
    if n == 0:
        return L.copy()
    if n == h * w:                          # no border: nothing to continue
        return np.zeros_like(L)
    if n <= DIRECT_MAX or min(h, w) < 16:
        return _direct(L, m)
    known = ~m
    lc, kc = _down(L * known[..., None], known.astype(np.float64))
    coarse = reference_harmonic(lc, kc == 0)
    out = L.copy()
    out[m] = _up(coarse, h, w)[m]
    return _direct(out, reference_seam_band(m, reference_seam_width(h)))


def reference_seam_band(hole: np.ndarray, width: int) -> np.ndarray:
    """The hole's pixels within ``width`` pixels (Euclidean, across the seam
    and through the poles) of a pixel outside it."""
    m = np.asarray(hole, dtype=bool)
    h, w = m.shape
    k = min(int(width) + 1, h)
    dist = ndimage.distance_transform_edt(_wrap_pad(m, k))
    kw = min(k, w)
    return m & (dist[k:k + h, kw:kw + w] <= width)


def reference_seam_width(height: int) -> int:
    """The default band: 4 pixels, or 1/128 of the
    rows (16 at 4096x2048)."""
    return max(4, int(height) // 128)


def reference_grow(mask: np.ndarray, k: int) -> np.ndarray:
    """``mask`` grown by ``k`` pixels (8-neighbours, across the seam and
    through the poles)."""
    m = np.asarray(mask, dtype=bool)
    if k <= 0:
        return m.copy()
    h, w = m.shape
    p = ndimage.binary_dilation(_wrap_pad(m, k), structure=np.ones((3, 3), bool), iterations=k)
    kh, kw = min(k, h), min(k, w)
    return p[kh:kh + h, kw:kw + w]


def reference_fill_dome(radiance, hole, margin=1, known=None):
    """The harmonic ``fill_dome`` as it was (float32, ``radiance`` outside
    ``hole``)."""
    m = np.asarray(hole, dtype=bool)
    grown = reference_grow(m, int(margin))
    if known is not None:
        grown |= ~np.asarray(known, dtype=bool)
    if grown.all():
        grown = m
    out = reference_harmonic(radiance, grown)
    out[~m] = np.asarray(radiance, dtype=np.float64)[~m]
    return np.maximum(out, 0.0).astype(np.float32)


def reference_cells_mesh(cells, height, width):
    """:func:`envydepth_usd.emissive.mesh.cells_mesh` as it was (faces
    wound by numpy)."""
    ci, cj = np.nonzero(cells.cells)
    return _assemble(cells.points, cells.rows, cells.cols, ci, cj, height, width,
                     cells.pixels, cells.lattice)


def _assemble(pts, rows, cols, ci, cj, height, width, pixels, lattice):
    """Vertices, texture coordinates and faces of the cells ``(ci, cj)``."""
    nr1, nc1 = pts.shape[:2]
    used = np.zeros((nr1, nc1), dtype=bool)
    north = rows[ci] == 0                  # cells whose top corners are the north pole
    south = rows[ci + 1] == height         # cells whose bottom corners are the south pole
    # corners each cell uses: top two unless at the north pole, bottom two unless south
    for di, dj, skip in ((0, 0, north), (0, 1, north), (1, 1, south), (1, 0, south)):
        used[ci[~skip] + di, cj[~skip] + dj] = True
    index = -np.ones((nr1, nc1), dtype=np.int64)
    ur, uc = np.nonzero(used)
    index[ur, uc] = np.arange(ur.size)
    points = [pts[ur, uc]]
    st = [np.stack([cols[uc] / width, 1.0 - rows[ur] / height], axis=1)]
    nv = ur.size
    # one pole vertex per pole cell, at the cell's middle s
    pole_cells = np.nonzero(north | south)[0]
    pole_index = -np.ones(ci.size, dtype=np.int64)
    pole_index[pole_cells] = nv + np.arange(pole_cells.size)
    if pole_cells.size:
        pr = np.where(north[pole_cells], 0, nr1 - 1)
        points.append(pts[pr, cj[pole_cells]])
        smid = 0.5 * (cols[cj[pole_cells]] + cols[cj[pole_cells] + 1]) / width
        st.append(np.stack([smid, np.where(north[pole_cells], 1.0, 0.0)], axis=1))
    points = np.concatenate(points) if ci.size else np.zeros((0, 3))
    st = np.concatenate(st).astype(np.float32) if ci.size else np.zeros((0, 2), np.float32)
    a = index[ci, cj]
    b = index[ci, cj + 1]
    c = index[ci + 1, cj + 1]
    d = index[ci + 1, cj]
    quad = ~(north | south)
    # north pole: (pole, bottom-right, bottom-left); south: (top-left, top-right,
    # pole); a cell spanning both poles (a lattice as tall as the probe) has none
    blocks = [np.stack([a, b, c, d], axis=1)[quad],
              np.stack([pole_index, c, d], axis=1)[north & ~south],
              np.stack([a, b, pole_index], axis=1)[south & ~north]]
    blocks = [_wind(points, f) for f in blocks]
    counts = np.concatenate([np.full(f.shape[0], f.shape[1]) for f in blocks])
    indices = np.concatenate([f.reshape(-1) for f in blocks])
    return LayerMesh(points=points, st=st, face_vertex_counts=counts.astype(np.int32),
                     face_vertex_indices=indices.astype(np.int32), pixels=pixels,
                     lattice=lattice)


def _wind(points, faces):
    """The faces (``(F, n)`` vertex indices) in the order whose right-handed
    normal faces the origin."""
    if faces.shape[0] == 0:
        return faces
    p = points[faces]                                   # (F, n, 3)
    # the normal from the diagonals (a quad) or two edges (a triangle)
    if faces.shape[1] == 4:
        n = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    else:
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    away = (n * p.mean(axis=1)).sum(axis=1) > 0
    out = faces.copy()
    out[away] = out[away][:, ::-1]
    return out


def reference_emissive_representation(recon, *, lattice: int | None = None,
                            weld: str | None = "nearest") -> EmissiveRepresentation:
    """:func:`envydepth_usd.emissive.emissive_representation` composed of
    the reference steps (the cells, meshes, textures and fill as they were;
    the weld and the composition are the product's, unchanged).

    Parameters
    ----------
    recon : Reconstruction
        The extraction result (:func:`envydepth_usd.pipeline.extract`).
    lattice : int, optional
        Pixels per mesh cell side; by default
        :func:`~.mesh.default_lattice` (1 up to 1024x512).
    weld : {"nearest", "farthest"} or None
        How the layers' meshes are welded where they meet
        (:func:`~.weld.weld_corners`: one vertex on each shared corner's
        ray, the nearest of the layers' hits by default); None leaves every
        vertex on its own primitive and cracks between the layers.

    Returns
    -------
    EmissiveRepresentation
    """
    radiance = np.asarray(recon.radiance, dtype=np.float32)
    h, w = radiance.shape[:2]
    lattice = default_lattice(h, w) if lattice is None else int(lattice)
    by_name = {lr.name: lr for lr in recon.layers}
    names, cells = [], []
    for lr in recon.local_layers:
        if not lr.local.any():
            continue
        ref = None
        if lr.layer.primitive.type == "extrusion":
            ref = by_name[lr.layer.primitive.params["reference"]].selection
        c = reference_layer_cells(lr, h, w, lattice, reference_selection=ref)
        if c.cells.any():
            names.append(lr.name)
            cells.append(c)
    # where layers meet, one vertex on the corner's ray for all (no crack)
    if weld is not None:
        cells, _ = weld_corners(cells, h, w, rule=weld)
    covered = np.zeros((h, w), dtype=bool)
    for c in cells:
        covered |= c.pixels
    # The distant part as the lights residual has it, but with the true
    # radiance at the local pixels no mesh covers (exact at the centre).
    dome = radiance.copy()
    for s in recon.suns:
        if s.pixels is not None and s.fill is not None:   # None: read back from a stage
            dome[s.pixels] = s.fill
    # The fill needs only the covered pixels, so it runs beside the meshes
    # and textures (numpy and scipy release the GIL: about half the time
    # on two cores).
    with ThreadPoolExecutor(max_workers=1) as pool:
        filled = (pool.submit(reference_fill_dome, dome, covered, known=_distant_pixels(recon))
                  if covered.any() else None)
        surfaces = []
        for name, c in zip(names, cells):
            m = reference_cells_mesh(c, h, w)
            surfaces.append(EmissiveSurface(
                name=name, points=m.points, st=m.st, face_vertex_counts=m.face_vertex_counts,
                face_vertex_indices=m.face_vertex_indices, pixels=m.pixels,
                texture=reference_layer_texture(radiance, m.pixels), lattice=lattice))
        if filled is not None:
            dome = filled.result()
    return EmissiveRepresentation(surfaces=surfaces, dome=dome, filled=covered)


def _distant_pixels(recon):
    """The pixels the fill reads: those of the distant layers, when any owns
    a pixel (the artist's word for what is far), else None (every pixel no
    surface covers). Unowned pixels between layers hold their surfaces'
    blurred edges."""
    distant = [k for k, lr in enumerate(recon.layers) if not lr.is_local]
    if not distant:
        return None
    known = np.isin(recon.owner, distant)
    return known if known.any() else None
