"""A hand-built emissive representation for the USD tests.

Independent of envydepth_usd.emissive's algorithms: each local layer's
surface is one quad per VPL pixel, its corners on the rays of the pixel's
lattice corners at the VPL's distance (a faceted sphere patch, not the
primitive: what the writer authors does not depend on where the vertices
lie), st at the corners by the module convention (s = c / W, t = 1 - r / H),
wound toward the probe centre; the texture is the probe's radiance at the
pixels and the dome is the residual with a constant where the surfaces
cover it.
"""

from __future__ import annotations

import numpy as np

from envydepth_usd.emissive import EmissiveRepresentation, EmissiveSurface
from envydepth_usd.latlong import uv_to_direction


def surface_for_pixels(name, pixels, distance, radiance, shape, lattice=1):
    """One quad per pixel of ``pixels`` ((N, 2) rows and columns), its
    corners at ``distance`` (N,) from the centre."""
    h, w = shape
    pixels = np.asarray(pixels, dtype=np.int64).reshape(-1, 2)
    r, c = pixels[:, 0], pixels[:, 1]
    corners = [(r, c), (r, c + 1), (r + 1, c + 1), (r + 1, c)]      # TL, TR, BR, BL
    points, st = [], []
    for rr, cc in corners:
        d = uv_to_direction(cc / w, rr / h)
        points.append(d * np.asarray(distance, dtype=np.float64)[:, None])
        st.append(np.stack([cc / w, 1.0 - rr / h], axis=1))
    n = len(pixels)
    points = np.stack(points, axis=1).reshape(-1, 3)
    st = np.stack(st, axis=1).reshape(-1, 2).astype(np.float32)
    quads = np.arange(4 * n, dtype=np.int32).reshape(n, 4)
    # toward the centre: flip where the normal (p2 - p0) x (p3 - p1) points away
    p = points.reshape(n, 4, 3)
    normal = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    flip = np.einsum("ij,ij->i", normal, p.sum(axis=1)) > 0
    quads = np.where(flip[:, None], quads[:, ::-1], quads)
    mask = np.zeros(shape, dtype=bool)
    mask[r, c] = True
    texture = np.zeros((h, w, 3), dtype=np.float32)
    texture[r, c] = radiance
    return EmissiveSurface(name=name, points=points, st=st,
                           face_vertex_counts=np.full(n, 4, dtype=np.int32),
                           face_vertex_indices=quads.ravel(), pixels=mask, texture=texture,
                           lattice=lattice)


def handmade_emissive(recon, fill=(0.25, 0.5, 1.0)) -> EmissiveRepresentation:
    """The representation described in the module docstring."""
    residual = np.asarray(recon.residual, dtype=np.float32)
    shape = residual.shape[:2]
    surfaces = [surface_for_pixels(lr.name, lr.vpls.pixels, lr.vpls.distance,
                                   lr.vpls.radiance, shape)
                for lr in recon.local_layers if len(lr.vpls)]
    filled = np.zeros(shape, dtype=bool)
    for s in surfaces:
        filled |= s.pixels
    dome = residual.copy()
    dome[filled] = fill
    return EmissiveRepresentation(surfaces=surfaces, dome=dome, filled=filled)
