"""The proposal: a whole annotation document from the probe and the camera
height.

Interior or exterior (:func:`decide_scene`): a probe whose sky pixels
(:func:`.regions.sky_pixels`: above the horizon, bluish, at least half the
upper hemisphere's median brightness, not a compact source) more than
:data:`SKY_ELEVATION_DEG` above the horizon cover at least :data:`SKY_SHARE`
of the sphere is an exterior; else an interior. Windows seldom reach that
high seen from where a probe stands (blender-data's ``interior.exr``: 0.3 %;
its ``courtyard.exr``: 3.1 %, the street canyon 6.7 %).

An interior becomes a floor (``horizontal_plane`` at ``-camera_height``), a
ceiling (``horizontal_plane`` at its estimated height) and the walls (an
``extrusion`` on the floor); an exterior the ground (``horizontal_plane``),
the facades (an ``extrusion`` on the ground) and the sky (``distant``), with
no stroke on the compact sources, which the extraction then takes as
DistantLights (:mod:`envydepth_usd.sun`); indoors such a source (a lamp) gets
an include cap of the layer around it, so it stays local there. Each layer's include strokes paint
its region (:mod:`.regions`) away from its edges, its exclude strokes the
neighbouring regions near its edges (:mod:`.painting`).

The ceiling's height: in every image column where the walls meet both the
floor and the ceiling, the floor contact gives the wall's distance
(:func:`envydepth_usd.primitives.extrusion_foot`) and the ceiling contact's
elevation the ceiling's height at that distance; the estimate is the median
over the columns, its range their 10th to 90th percentile.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..annotations import parse_annotations
from ..errors import EnvyDepthWarning, InputError
from ..limits import LENGTH_RANGE
from ..primitives import extrusion_foot
from .painting import HORIZON_RING_DEG, latitude_ring, region_strokes, stroke
from .regions import (HORIZON_BAND_DEG, NADIR_CAP_DEG, ZENITH_CAP_DEG, competing_labels, distance_to_outside,
                      find_sources, latitude_map, sky_pixels, solid_angle_share, work_probe)

__all__ = ["SCENES", "SKY_SHARE", "SKY_ELEVATION_DEG", "BRUSH_DEG", "MARGIN_DEG", "BORDER_DEG",
           "CeilingEstimate", "Proposal", "decide_scene", "estimate_ceiling", "propose"]

SCENES = ("interior", "exterior")
#: The interior/exterior rule: an exterior's sky, above SKY_ELEVATION_DEG,
#: covers at least this share of the sphere.
SKY_SHARE = 0.01
SKY_ELEVATION_DEG = 30.0
#: Brush radius of the proposed strokes, degrees.
BRUSH_DEG = 2.0
#: How far inside its region's edge every proposed cap stays, degrees: the
#: strip the selection engine decides at full resolution.
MARGIN_DEG = 2.0
#: Exclude strokes are painted on the other regions up to this far from a
#: layer's region, degrees.
BORDER_DEG = 12.0
#: Columns with both contacts needed for a measured ceiling (share of all).
MIN_CEILING_COLUMNS = 0.05
#: An exterior has a roof over the probe (a horizontal_plane layer) when at
#: least this share of the zenith cap is not sky.
ROOF_SHARE = 0.5
#: Outdoors, the ground's ``max_distance`` in camera heights: beyond it (less
#: than 1.2 degrees below the horizon) its pixels stay in the dome.
GROUND_REACH = 50.0
#: Ceiling height assumed when it cannot be measured: a 2.5 m room.
ROOM_HEIGHT = 2.5


@dataclass(frozen=True)
class CeilingEstimate:
    """The height of a ceiling (or an exterior's roof) above the probe
    (metres), its range (10th and 90th percentile over the columns), how
    many image columns measured it, whether it is the assumed
    :data:`ROOM_HEIGHT` (nothing measured) and the three layers' names
    (ceiling, walls, floor) the message uses."""

    height: float
    low: float
    high: float
    columns: int
    assumed: bool = False
    names: tuple = ("ceiling", "walls", "floor")

    def message(self) -> str:
        """The warning that reports the estimate."""
        top, side, bottom = self.names
        if self.assumed:
            return (f"{top}: no image column shows the {side} meeting both {bottom} and {top}; "
                    f"assumed at {self.height:.2f} m above the probe (a {ROOM_HEIGHT:g} m room); "
                    f"set the {top} layer's height")
        return (f"{top}: estimated at {self.height:.2f} m above the probe (range "
                f"{self.low:.2f}-{self.high:.2f} m over {self.columns} image columns where the {side} "
                f"meet {bottom} and {top}); check the {top} layer's height")


@dataclass(frozen=True)
class Proposal:
    """What :func:`propose` returns: the ``document`` (a dict in the
    annotation document's form, valid), the ``scene`` (``interior`` or
    ``exterior``), share of the sphere its sky covers above :data:`SKY_ELEVATION_DEG`
    (``sky_share``, which decided it), the ``ceiling`` estimate (interiors) and the reduced probe's ``labels``
    (``(h, w)``, the layer index of every pixel)."""

    document: dict
    scene: str
    sky_share: float
    ceiling: CeilingEstimate | None
    labels: np.ndarray


def decide_scene(radiance, sources=None) -> tuple[str, float]:
    """``('exterior' | 'interior', sky share)`` by the documented rule
    (``sources``: :func:`.regions.find_sources` of the probe, if known)."""
    small = work_probe(radiance)
    sources = find_sources(radiance) if sources is None else sources
    sky = sky_pixels(small, sources.pixels)
    share = solid_angle_share(sky & (latitude_map(*sky.shape) > SKY_ELEVATION_DEG))
    return ("exterior" if share >= SKY_SHARE else "interior"), share


def estimate_ceiling(walls, floor, ceiling, camera_height: float,
                     names=("ceiling", "walls", "floor")) -> CeilingEstimate:
    """The ceiling's height from where the walls meet floor and ceiling in
    the same image columns (module docstring); ``names`` for its message."""
    rho_floor, _ = extrusion_foot(walls, floor, -camera_height)
    rho_unit, _ = extrusion_foot(walls, ceiling, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = rho_floor / rho_unit
    c = c[np.isfinite(c) & (c > 0)]
    if c.size < MIN_CEILING_COLUMNS * walls.shape[1]:
        hgt = max(ROOM_HEIGHT - camera_height, 0.1 * ROOM_HEIGHT)
        return CeilingEstimate(hgt, hgt, hgt, int(c.size), assumed=True, names=tuple(names))
    lo, med, hi = np.percentile(c, [10, 50, 90])
    return CeilingEstimate(float(med), float(lo), float(hi), int(c.size), names=tuple(names))


def _check_height(camera_height) -> float:
    lo, hi = LENGTH_RANGE
    try:
        hgt = float(camera_height)
    except (TypeError, ValueError):
        hgt = float("nan")
    if not (lo <= hgt <= hi):
        raise InputError(f"the camera height must be a number of metres from {lo:g} to {hi:g} "
                         f"(the probe's height above the floor or ground), found {camera_height!r}",
                         "--camera-height")
    return hgt


def _layer_strokes(label, k, blocked=None, side=None):
    """Include strokes on region ``k`` and exclude strokes on its neighbours
    near its edge; none on ``blocked`` pixels. ``side``: ``'below'`` for a
    layer below the horizon (a floor), ``'above'`` for one above it (a
    ceiling, the sky), which then gets rings of exclude strokes on the other
    side of the horizon."""
    region = label == k
    free = None if blocked is None else ~blocked
    inc = region_strokes(region, "include", BRUSH_DEG, MARGIN_DEG, within=free)
    near = distance_to_outside(~region) <= BORDER_DEG
    exc = region_strokes(~region, "exclude", BRUSH_DEG, MARGIN_DEG,
                         within=near if free is None else near & free)
    if side is not None:
        sign = 1.0 if side == "below" else -1.0
        exc += [latitude_ring("exclude", BRUSH_DEG, sign * lat) for lat in HORIZON_RING_DEG]
        # and the first degree: a ray just past the horizon misses the plane
        exc.append(latitude_ring("exclude", 1.0, sign * 1.0))
    return inc + exc


def _interior(small, camera_height, sources):
    h, w = small.shape[:2]
    lat = latitude_map(h, w)
    cand = np.stack([lat < -90.0 + NADIR_CAP_DEG, lat > 90.0 - ZENITH_CAP_DEG,
                     np.abs(lat) < HORIZON_BAND_DEG])
    label = competing_labels(small, cand).label
    # a floor lies below the horizon, a ceiling above it
    label[(label == 0) & (lat >= 0)] = 2
    label[(label == 1) & (lat <= 0)] = 2
    ceiling = estimate_ceiling(label == 2, label == 0, label == 1, camera_height)
    # a lamp stays local, on the surface around it: an include cap on it
    lamps = [[], [], []]
    h, w = label.shape
    for (u, v), rad in zip(sources.centres, sources.radii):
        k = label[min(int(v * h), h - 1), min(int(u * w), w - 1)]
        lamps[k].append(stroke("include", max(rad, 0.25), [(u, v)]))
    layers = [
        {"name": "floor", "primitive": {"type": "horizontal_plane", "height": -camera_height},
         "strokes": lamps[0] + _layer_strokes(label, 0, side="below")},
        {"name": "ceiling", "primitive": {"type": "horizontal_plane", "height": ceiling.height},
         "strokes": lamps[1] + _layer_strokes(label, 1, side="above")},
        {"name": "walls", "primitive": {"type": "extrusion", "reference": "floor"},
         "strokes": lamps[2] + _layer_strokes(label, 2)},
    ]
    return layers, label, ceiling


def _exterior(small, camera_height, sources):
    from scipy.ndimage import binary_dilation
    h, w = small.shape[:2]
    lat = latitude_map(h, w)
    sources = sources.pixels
    sky = sky_pixels(small, sources)
    near_sky = binary_dilation(np.pad(sky, ((0, 0), (3, 3)), mode="wrap"), iterations=3)[:, 3:-3]
    zenith = lat > 90.0 - ZENITH_CAP_DEG
    roof = zenith & ~near_sky & ~sources
    # a roof over the probe (a porch, an arcade): most of the zenith is not sky
    has_roof = roof.sum() >= ROOF_SHARE * zenith.sum()
    cand = [(lat < -90.0 + NADIR_CAP_DEG) & ~sources,
            (lat >= 0) & (lat < 15.0) & ~near_sky & ~sources & ~zenith,
            sky] + ([roof] if has_roof else [])
    label = competing_labels(small, np.stack(cand), blocked=sources).label
    # the ground lies below the horizon, the sky and a roof above it
    label[(label == 0) & (lat >= 0)] = 1
    label[(label == 2) & (lat <= 0)] = 0
    label[(label == 3) & (lat <= 0)] = 1
    # the ground near the horizon is as good as distant (and its VPLs' d^2 huge)
    far = min(GROUND_REACH * camera_height, LENGTH_RANGE[1])
    layers = [{"name": "ground", "primitive": {"type": "horizontal_plane", "height": -camera_height,
                                               "max_distance": round(far, 6)},
               "strokes": _layer_strokes(label, 0, sources, side="below")}]
    estimate = None
    if has_roof:
        estimate = estimate_ceiling(label == 1, label == 0, label == 3, camera_height,
                                    names=("roof", "facades", "ground"))
        layers.append({"name": "roof", "primitive": {"type": "horizontal_plane",
                                                     "height": estimate.height},
                       "strokes": _layer_strokes(label, 3, sources, side="above")})
    layers += [{"name": "facades", "primitive": {"type": "extrusion", "reference": "ground"},
                "strokes": _layer_strokes(label, 1, sources)},
               {"name": "sky", "primitive": {"type": "distant"},
                "strokes": _layer_strokes(label, 2, sources, side="above")}]
    return layers, label, estimate


def propose(radiance, camera_height: float, *, scene: str | None = None,
            probe: str = "probe.exr") -> Proposal:
    """A whole annotation document for a probe.

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
        The probe's radiance (working space).
    camera_height : float
        The probe's height above the floor or ground, metres.
    scene : {'interior', 'exterior'}, optional
        Forces the kind of scene; by default :func:`decide_scene`.
    probe : str
        The document's ``probe`` field.

    Returns
    -------
    Proposal
        Its document is valid (checked by the annotation loader). The
        ceiling's estimate is also reported as an :class:`EnvyDepthWarning`.
    """
    hgt = _check_height(camera_height)
    if scene is not None and scene not in SCENES:
        raise InputError(f"unknown scene {scene!r}; expected one of {', '.join(SCENES)}", "--scene")
    small = work_probe(radiance)
    sources = find_sources(radiance)
    decided, share = decide_scene(radiance, sources)
    kind = scene or decided
    if kind == "interior":
        layers, label, ceiling = _interior(small, hgt, sources)
    else:
        layers, label, ceiling = _exterior(small, hgt, sources)
    # a surface the probe does not show (no region, so no include stroke)
    # would be an empty layer: left out
    layers = [lay for lay in layers if any(st["mode"] == "include" for st in lay["strokes"])]
    kept = {lay["name"] for lay in layers}
    layers = [lay for lay in layers                 # and an extrusion needs its reference
              if lay["primitive"]["type"] != "extrusion" or lay["primitive"]["reference"] in kept]
    if ceiling is not None and ceiling.names[0] not in [lay["name"] for lay in layers]:
        ceiling = None
    doc = {"format": "envydepth-annotations", "version": 1, "probe": probe,
           "probe_colorspace": None, "layers": layers}
    parse_annotations(doc)          # a proposal is always a valid document
    if ceiling is not None:
        warnings.warn(ceiling.message(), EnvyDepthWarning, stacklevel=2)
    return Proposal(document=doc, scene=kind, sky_share=share, ceiling=ceiling, labels=label)
