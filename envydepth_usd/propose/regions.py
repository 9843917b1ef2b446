"""The proposal's first stage: which pixels are floor, ceiling, walls, ground,
sky or facades, before any stroke is written.

Candidate seeds (a cap around the nadir, one around the zenith, a band at the
horizon, the sky's pixels outdoors) are propagated together by the selection
engine (:func:`~envydepth_usd.selection.propagate`), each layer's seeds held as
exclude seeds of every other, on the probe reduced to :data:`WORK_ROWS` rows;
every pixel goes to the layer whose propagated value is the largest. The
selection engine thus decides where one surface ends and the next begins, as
it will when the proposal's strokes are extracted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..colour import luminance
from ..latlong import direction_to_uv, pixel_directions, row_latitudes, row_solid_angles
from ..selection import propagate, range_guide
from ..sun import candidate_regions

__all__ = ["WORK_ROWS", "NADIR_CAP_DEG", "ZENITH_CAP_DEG", "HORIZON_BAND_DEG", "SKY_BLUE_RATIO",
           "SKY_BRIGHTNESS", "Labels", "latitude_map", "solid_angle_share", "work_probe",
           "sky_pixels", "Sources", "find_sources", "competing_labels", "distance_to_outside"]

#: Rows of the reduced probe the labels are computed on (1.4 degrees a pixel).
WORK_ROWS = 128
#: Angular radius of the floor's (ground's) candidate seed around the nadir:
#: a floor seen from a height H reaches at least this far from the nadir
#: unless a wall stands closer than H tan(20 deg) = 0.36 H.
NADIR_CAP_DEG = 20.0
#: The same for the ceiling, around the zenith.
ZENITH_CAP_DEG = 20.0
#: Half-height of the walls' candidate seed around the horizon (indoors every
#: wall crosses the horizon).
HORIZON_BAND_DEG = 4.0
#: Sky pixels are bluish: blue over red at least this ratio.
SKY_BLUE_RATIO = 1.1
#: ... and at least this share of the upper hemisphere's median luminance.
SKY_BRIGHTNESS = 0.5


@dataclass(frozen=True)
class Labels:
    """Per pixel of the reduced probe, the index of the layer it goes to
    (``label``, ``(h, w)`` int) and the propagated values behind it
    (``soft``, ``(K, h, w)``)."""

    label: np.ndarray
    soft: np.ndarray


def work_probe(radiance, rows: int = WORK_ROWS) -> np.ndarray:
    """The probe reduced to about ``rows`` rows by averaging whole blocks of
    pixels (a probe that small or smaller is returned as float32)."""
    r = np.asarray(radiance, dtype=np.float32)
    h, w = r.shape[:2]
    f = max(1, h // rows)
    if f == 1:
        return r
    hh = h // f
    ww = min(2 * hh, w // f)          # 2:1 like the probe (a 1000x500 one is 332x166)
    return r[:hh * f, :ww * f].reshape(hh, f, ww, f, 3).mean(axis=(1, 3), dtype=np.float64) \
        .astype(np.float32)


def latitude_map(h: int, w: int) -> np.ndarray:
    """Latitude in degrees of every pixel, ``(h, w)``."""
    return np.broadcast_to(np.degrees(row_latitudes(h))[:, None], (h, w))


@dataclass(frozen=True)
class Sources:
    """The compact, very bright sources the sun rule finds in the probe at
    its own resolution (:func:`envydepth_usd.sun.candidate_regions`, as the
    extraction will): ``pixels`` on the reduced probe (``(h, w)`` bool, two
    pixels wider) and each source's ``centres`` (``(u, v)``) and angular
    ``radii`` (degrees)."""

    pixels: np.ndarray
    centres: list
    radii: list


def find_sources(radiance, rows: int = WORK_ROWS) -> Sources:
    """:class:`Sources` of the probe, its pixels on the probe reduced as
    :func:`work_probe` reduces it."""
    from scipy.ndimage import binary_dilation
    r = np.asarray(radiance, dtype=np.float32)
    h, w = r.shape[:2]
    f = max(1, h // rows)
    hh = h // f
    ww = min(2 * hh, w // f)          # 2:1 like the probe (a 1000x500 one is 332x166)
    out = np.zeros((hh, ww), dtype=bool)
    centres, radii = [], []
    omega = row_solid_angles(h, w)
    for m in candidate_regions(r):
        out |= m[:hh * f, :ww * f].reshape(hh, f, ww, f).any(axis=(1, 3))
        rows_, cols = np.nonzero(m)
        wts = luminance(r[rows_, cols]) * omega[rows_]
        d = (pixel_directions(h, w)[rows_, cols] * wts[:, None]).sum(axis=0)
        u, v = direction_to_uv(d / np.linalg.norm(d))
        centres.append((float(u) % 1.0, float(v)))
        area = float(omega[rows_].sum())
        radii.append(float(np.degrees(np.arccos(max(1.0 - area / (2.0 * np.pi), -1.0)))))
    if out.any():
        out = binary_dilation(np.pad(out, ((0, 0), (2, 2)), mode="wrap"), iterations=2)[:, 2:-2]
    return Sources(out, centres, radii)


def sky_pixels(radiance, sources=None) -> np.ndarray:
    """The documented sky rule: pixels above the horizon (latitude over 2
    degrees), bluish (blue at least :data:`SKY_BLUE_RATIO` times red) and at
    least :data:`SKY_BRIGHTNESS` times the median luminance of the upper
    hemisphere (a zenith's deep blue is half as bright as the sky near the
    horizon; a facade in shade is bluish too, but darker), less the compact
    sources (``sources``)."""
    r = np.asarray(radiance, dtype=np.float32)
    h, w = r.shape[:2]
    lat = latitude_map(h, w)
    y = luminance(r)
    up = lat > 2.0
    bright = y >= SKY_BRIGHTNESS * np.median(y[up])
    blue = r[..., 2] >= SKY_BLUE_RATIO * np.maximum(r[..., 0], 1e-12)
    sky = up & bright & blue
    if sources is not None:
        sky &= ~sources
    return sky


def solid_angle_share(mask) -> float:
    """Share of the sphere's solid angle a mask covers."""
    h, w = mask.shape
    return float(row_solid_angles(h, w) @ mask.sum(axis=1) / (4.0 * np.pi))


def competing_labels(radiance, candidates, blocked=None) -> Labels:
    """Propagate candidate seeds against each other and give every pixel to
    the largest propagated value.

    Parameters
    ----------
    radiance : (h, w, 3) ndarray
        The reduced probe.
    candidates : (K, h, w) bool ndarray
        Each layer's candidate seed; a pixel in two candidates is held
        out of both.
    blocked : (h, w) bool ndarray, optional
        Pixels held as exclude seeds of every layer (the compact sources).

    Returns
    -------
    Labels
    """
    cand = np.asarray(candidates, dtype=bool)
    k = cand.shape[0]
    seeds = np.zeros(cand.shape, dtype=np.float32)
    anyc = cand.sum(axis=0)
    for i in range(k):
        seeds[:, cand[i]] = -1.0
    for i in range(k):
        seeds[i, cand[i] & (anyc == 1)] = 1.0
    if blocked is not None:
        seeds[:, blocked] = -1.0
    soft = propagate(range_guide(radiance), seeds)
    label = np.argmax(soft, axis=0).astype(np.int64)
    return Labels(label=label, soft=soft)


def distance_to_outside(mask) -> np.ndarray:
    """Great-circle distance in degrees from every pixel of ``mask`` to the
    nearest pixel centre outside it (0 outside; 180 if nothing is outside)."""
    mask = np.asarray(mask, dtype=bool)
    h, w = mask.shape
    out = np.zeros((h, w))
    if not mask.any():
        return out
    if mask.all():
        out[:] = 180.0
        return out
    # pixels outside that touch the mask (4-neighbours, across the seam)
    edge = ~mask & (np.roll(mask, 1, 1) | np.roll(mask, -1, 1))
    edge[1:] |= ~mask[1:] & mask[:-1]
    edge[:-1] |= ~mask[:-1] & mask[1:]
    d = pixel_directions(h, w)
    tree = cKDTree(d[edge])
    chord, _ = tree.query(d[mask])
    out[mask] = np.degrees(2.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0)))
    return out
