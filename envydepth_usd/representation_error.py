"""The two representations' irradiance error against a synthetic truth.

A synthetic scene (:mod:`.synthetic`) renders its probe at the centre, the
extraction (:func:`.pipeline.extract`) turns the probe and the artist's
annotation into a :class:`~.reconstruction.Reconstruction`, and at
receivers 0.3-1.5 m from the probe centre three irradiances are compared:

* the **truth**: the scene rendered as a probe at the receiver
  (:meth:`.synthetic.Room.irradiance`), the sun's disk added where the
  scene lets it through (:func:`true_irradiance`) with the irradiance the
  stage's DistantLight holds: the two representations share that light, and
  the rendered probe's few samples over a 1 degree disk make its measured
  irradiance differ from the disk's by ~2 % (``truth_disk``, reported too);
* the **lights** representation, as a stage lights a renderer: the
  residual dome (black where local layers took pixels) summed over every
  pixel, the layers' cluster lights (the stage's budget, one-sided
  Lambertian, :func:`.lights.reduce_vpls`) and the suns, none occluded;
* the **emissive** representation: the textured proxies, the filled dome
  past them and the suns, occluded by the proxies
  (:func:`.proxy_light.proxy_irradiance`).

The error is the RMS (and max) relative luminance error over the receivers
(:func:`.lights.relative_errors`). Used by ``tests/test_representation_error.py``
(the issue's bound) and ``benchmarks/bench_emissive.py`` (the table in
benchmarks/README.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .defaults import DEFAULT_BUDGET

__all__ = ["SCENES", "Case", "scene_case", "receivers", "RepresentationErrors",
           "true_irradiance", "lights_irradiance", "representation_errors"]

#: The synthetic scenes measured: the box room (window, lamp, six layers) and
#: the street canyon (two facades, open sky, a low sun).
SCENES = ("room", "canyon")


@dataclass
class Case:
    """A synthetic scene and its extraction."""

    name: str
    scene: object          # synthetic.Room
    recon: object          # Reconstruction


def scene_case(name: str, height: int = 128) -> Case:
    """The scene ``name`` (:data:`SCENES`) rendered at ``height x 2 height``
    and extracted with its annotation."""
    from . import synthetic
    from .annotations import parse_annotations
    from .pipeline import extract
    from .probe import probe_from_array

    if name == "room":
        scene = synthetic.box_room()
        doc = synthetic.room_annotation(scene, window_distance=3.0)
        rad = scene.render(height, 2 * height, supersample=2)[0]
    elif name == "canyon":
        # without the sun's halo: the sun's pixels then hold its disk alone
        # and its DistantLight the disk's irradiance; the halo's share is the
        # sun detection's (tests/test_sun.py), the same in both
        # representations, and would blur their comparison
        from dataclasses import replace
        scene = synthetic.street_canyon()
        scene = replace(scene, sun=replace(scene.sun, halo_radiance=(0.0, 0.0, 0.0)))
        cp = synthetic.canyon_probe(height, scene=scene)
        doc, rad = synthetic.canyon_annotation(), cp.radiance
    else:
        raise ValueError(f"unknown scene {name!r}; one of {SCENES}")
    doc = dict(doc, version=2)
    recon = extract(parse_annotations(doc), probe=probe_from_array(np.maximum(rad, 0)))
    return Case(name, scene, recon)


def receivers(case: Case, n: int = 24, r_min: float = 0.3, r_max: float = 1.5,
              clearance: float = 0.2):
    """``n`` deterministic receivers ``r_min``..``r_max`` from the probe
    centre, at least ``clearance`` in front of every surface of the scene
    (its floor, ceiling and wall planes), one normal each.

    The candidates are a spherical Fibonacci lattice of 4 n directions at
    radii in a golden-ratio sequence; every k-th of those in the clear is
    taken, so the receivers spread over every direction from the centre
    (above, below and around it). The normals are a second Fibonacci
    lattice, in reverse order.

    Returns
    -------
    points, normals : (M, 3) ndarray, M <= n
    """
    from .lights import fibonacci_directions
    room = case.scene
    k = 4 * n
    radii = r_min + (r_max - r_min) * ((np.arange(k) * 0.6180339887498949) % 1.0)
    cand = fibonacci_directions(k) * radii[:, None]
    gap = cand[:, 1] - room.floor_y
    if room.ceiling_y is not None:
        gap = np.minimum(gap, room.ceiling_y - cand[:, 1])
    poly = np.asarray(room.wall_xz, dtype=np.float64).reshape(-1, 2)
    if len(poly):
        e = np.roll(poly, -1, axis=0) - poly
        nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
        off = (poly * nrm).sum(1)
        sign = np.where(off < 0, -1.0, 1.0)      # the centre (origin) is inside
        gap = np.minimum(gap, ((off[None] - cand[:, [0, 2]] @ nrm.T) * sign[None]).min(1))
    pts = cand[gap > clearance]
    pts = pts[::max(1, len(pts) // n)][:n]
    return pts, fibonacci_directions(len(pts))[::-1].copy()


@dataclass
class RepresentationErrors:
    """Irradiances at the receivers ``(M, 3)`` and the relative luminance
    errors ``(max, rms)`` of each representation against ``truth``.

    ``truth`` takes the sun's irradiance as the stage holds it (common to
    both representations: the comparison is of the representations, not of
    the sun's detection); ``truth_disk`` the disk's own, and
    ``lights_error_disk``, ``emissive_error_disk`` against it.
    """

    truth: np.ndarray
    lights: np.ndarray
    emissive: np.ndarray
    lights_error: tuple
    emissive_error: tuple
    truth_disk: np.ndarray
    lights_error_disk: tuple
    emissive_error_disk: tuple


def true_irradiance(scene, points, normals, height: int = 256, suns=None) -> np.ndarray:
    """The scene's irradiance at each point for its normal (``(M, 3)``).

    :meth:`.synthetic.Room.irradiance` renders a probe at the point; a sun's
    disk (1 degree) would take a handful of its samples, so it is rendered
    without the disk (the halo stays) and the disk added in closed form,
    ``E max(0, n . d)`` where the ray toward its centre reaches the sky:
    ``E`` the disk's (radiance x solid angle), or, given ``suns`` (the
    stage's DistantSources), theirs (direction and irradiance as the
    extraction measured them, the visibility the scene's).
    """
    from dataclasses import replace
    from .synthetic import SKY
    sun = scene.sun
    bare = scene if sun is None else replace(scene, sun=replace(sun, radiance=(0.0, 0.0, 0.0)))
    out = np.array([bare.irradiance(x, n[None], height=height)[0]
                    for x, n in zip(points, normals)])
    if sun is None:
        return out
    sources = [(sun.unit(), sun.irradiance())] if suns is None else \
        [(np.asarray(s.direction, np.float64), np.asarray(s.irradiance, np.float64)) for s in suns]
    pts = np.asarray(points, dtype=np.float64)
    for d, e in sources:
        _, sid, _ = scene.trace(pts, np.broadcast_to(d, pts.shape))
        out += (np.maximum(np.asarray(normals) @ d, 0.0) * (sid == SKY))[:, None] * e[None]
    return out


def lights_irradiance(recon, points, normals, budget: int = DEFAULT_BUDGET) -> np.ndarray:
    """The ``lights`` representation's irradiance (module docstring)."""
    from .lights import LightSet, allocate_budget, reduce_vpls
    from .render import Lighting, irradiance
    sets = [lr.vpls for lr in recon.local_layers if len(lr.vpls)]
    shares = allocate_budget(sets, budget)
    ls = LightSet.concatenate([reduce_vpls(v, b) for v, b in zip(sets, shares)])
    E, _, _ = irradiance(points, normals, Lighting(dome=recon.residual, samples=None, lights=ls,
                                                   suns=tuple(recon.suns)))
    return E


def representation_errors(case: Case, points, normals, *, emissive=None,
                          budget: int = DEFAULT_BUDGET, truth_height: int = 256,
                          height: int = 256, floor: float = 0.05) -> RepresentationErrors:
    """Both representations against the truth at the receivers.

    Parameters
    ----------
    emissive : EmissiveRepresentation, optional
        Default: :func:`.emissive.emissive_representation` of the case.
    truth_height, height : int
        Rows of the truth's probes and of the emissive quadrature's grid.
    """
    from .emissive import emissive_representation
    from .lights import relative_errors
    from .proxy_light import proxy_irradiance, proxy_scene
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    truth = true_irradiance(case.scene, points, normals, truth_height, suns=case.recon.suns)
    disk = truth if case.scene.sun is None else \
        true_irradiance(case.scene, points, normals, truth_height)
    el = lights_irradiance(case.recon, points, normals, budget)
    rep = emissive_representation(case.recon) if emissive is None else emissive
    ee = proxy_irradiance(proxy_scene(rep), points, normals, suns=tuple(case.recon.suns),
                          height=height)
    return RepresentationErrors(truth, el, ee, relative_errors(el, truth, floor),
                                relative_errors(ee, truth, floor), disk,
                                relative_errors(el, disk, floor), relative_errors(ee, disk, floor))
