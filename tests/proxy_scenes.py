"""Emissive representations built from a synthetic scene's true geometry
(the tests' independent proxies, before any extraction)."""

import numpy as np

from envydepth_usd.emissive import EmissiveRepresentation, EmissiveSurface
from envydepth_usd.latlong import uv_to_direction


def lattice_surface(points, h, w, pixels, texture, name="scene"):
    """A mesh over the covered pixels of a lat-long lattice whose corner
    (r, c) is ``points[r, c]`` ((h + 1, w + 1, 3); column w a separate copy
    of column 0): a quad per covered pixel, wound toward the centre, st =
    (c / w, 1 - r / h)."""
    R, C = np.meshgrid(np.arange(h + 1), np.arange(w + 1), indexing="ij")
    st = np.stack([C / w, 1 - R / h], -1).reshape(-1, 2).astype(np.float32)
    r, c = np.nonzero(pixels)
    a = r * (w + 1) + c
    face = np.stack([a, a + 1, a + w + 2, a + w + 1], axis=1)
    pts = points.reshape(-1, 3)
    p = pts[face]
    nrm = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]) + np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0])
    out = (nrm * p.mean(1)).sum(1) > 0
    face[out] = face[out][:, ::-1]
    return EmissiveSurface(name, pts, st, np.full(len(face), 4, np.int32),
                           face.reshape(-1).astype(np.int32), pixels,
                           np.asarray(texture, np.float32), 1)


def true_proxies(room, h, supersample=2):
    """The ideal emissive representation of a synthetic scene at probe
    resolution h x 2h: one surface through the true hits of the rays through
    every pixel corner, over the pixels whose four corners all hit a surface,
    textured with the probe; the dome the probe elsewhere (the sky)."""
    w = 2 * h
    probe, _, _ = room.render(h, w, supersample=supersample)
    R, C = np.meshgrid(np.arange(h + 1), np.arange(w + 1), indexing="ij")
    d = uv_to_direction(C / w, R / h)
    t, _, pts = room.trace(np.zeros(3), d)
    ok = np.isfinite(t)
    cover = ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:] & ok[1:, 1:]
    surf = lattice_surface(np.where(ok[..., None], pts, 0.0), h, w, cover, probe)
    dome = np.where(cover[..., None], 0.0, probe).astype(np.float32)
    return EmissiveRepresentation([surf], dome, np.zeros((h, w), bool)), probe
