"""Directional light samples: a lat-long dome's and the distant sources'.

A sample is a unit direction and a weight (RGB) such that ``sum_s w_s
max(0, n . d_s)`` estimates the irradiance on a surface of normal n; the
preview renderer (:mod:`.render`) and the emissive representation's tracer
(:mod:`.proxy_light`) trace them as shadow rays without end.
"""

from __future__ import annotations

import numpy as np

from .latlong import pixel_directions, pixel_solid_angles
from .lights import LUMINANCE

__all__ = ["dome_samples", "disk_samples", "distant_samples"]


def dome_samples(radiance, samples: int | None = 1024):
    """Directional samples of a lat-long dome.

    Returns
    -------
    dirs : (S, 3) ndarray
        Unit directions.
    weights : (S, 3) ndarray
        ``L dOmega / p`` (importance sampling, averaged over S) or
        ``L dOmega`` (every pixel, ``samples=None``): ``sum_s weights_s
        max(0, n . dirs_s)`` estimates the irradiance.
    """
    L = np.asarray(radiance, dtype=np.float64)
    h, w = L.shape[:2]
    dirs = pixel_directions(h, w).reshape(-1, 3)
    dw = pixel_solid_angles(h, w).reshape(-1)
    Lw = L.reshape(-1, 3) * dw[:, None]
    if samples is None:
        keep = Lw.max(axis=1) > 0
        return dirs[keep], Lw[keep]
    p = np.maximum(Lw @ LUMINANCE, 0.0)
    total = p.sum()
    if total <= 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    cdf = np.cumsum(p) / total
    u = (np.arange(samples) + 0.5) / samples          # stratified, deterministic
    idx = np.minimum(np.searchsorted(cdf, u), len(p) - 1)
    prob = p[idx] / total
    return dirs[idx], Lw[idx] / (prob[:, None] * samples)


def disk_samples(direction, angle_deg: float, samples: int = 16) -> np.ndarray:
    """Stratified, deterministic unit directions over a cone.

    The cone is centred on ``direction`` with angular diameter ``angle_deg``.
    The samples come in pairs on opposite sides of the axis (so that their
    mean is on it and a tilted receiver's mean cosine is the centre's): pair
    k of ``S / 2`` (an odd count is rounded up) sits at polar angle
    ``theta_k`` with ``1 - cos theta_k = (k + 1/2) / (S / 2) (1 - cos(angle /
    2))`` and azimuths ``k`` times the golden angle and that plus pi (a
    sunflower pattern): equal solid angle each. One sample, or an angle of
    0, is the centre itself.

    Returns
    -------
    (S, 3) ndarray
        ``S = samples`` rounded up to even (1 stays 1).
    """
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    d = d / np.linalg.norm(d)
    samples = max(int(samples), 1)
    half = np.radians(max(float(angle_deg), 0.0)) / 2
    if samples == 1 or half == 0:
        return np.tile(d, (samples, 1))
    pairs = (samples + 1) // 2
    k = np.arange(pairs)
    one_minus_cos = (k + 0.5) / pairs * (1 - np.cos(half))
    theta = np.repeat(np.arccos(1 - one_minus_cos), 2)
    phi = np.repeat(k * np.pi * (3 - np.sqrt(5)), 2) + np.tile([0.0, np.pi], pairs)
    # an orthonormal frame around d
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t = np.cross(d, a)
    t /= np.linalg.norm(t)
    b = np.cross(d, t)
    st = np.sin(theta)
    out = (np.cos(theta)[:, None] * d + (st * np.cos(phi))[:, None] * t
           + (st * np.sin(phi))[:, None] * b)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def distant_samples(suns, samples: int = 16):
    """Directional samples of distant sources, like :func:`dome_samples`'s.

    Each source gives ``samples`` directions over its disk
    (:func:`disk_samples`), each weighted ``irradiance / samples``, so that
    ``sum_s weights_s max(0, n . dirs_s)`` is its irradiance on a surface of
    normal n (``irradiance (n . d)`` for a surface the whole disk lights).

    Returns
    -------
    dirs : (S, 3) ndarray
    weights : (S, 3) ndarray
    """
    dirs, wts = [np.zeros((0, 3))], [np.zeros((0, 3))]
    for sun in suns:
        e = np.asarray(sun.irradiance, dtype=np.float64).reshape(3)
        d = disk_samples(sun.direction, sun.angle, samples)
        dirs.append(d)
        wts.append(np.tile(e / len(d), (len(d), 1)))
    return np.concatenate(dirs), np.concatenate(wts)
