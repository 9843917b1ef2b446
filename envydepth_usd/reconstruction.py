"""Plain dataclasses passed between the pipeline and its writers.

No algorithm lives here: :mod:`.pipeline` fills these in, :mod:`.usd` writes and
reads them, the CLI and the GUI show them.

Frame and units
---------------
================  ==========================================================
frame             probe centre at the origin, +Y up, metres
``positions``     VPL positions (m), ``(N, 3)`` float64
``normals``       unit VPL normals, facing the probe, ``(N, 3)`` float64
``intensity``     radiant intensity ``I = L dOmega d^2 / cos(theta)``
                  (probe radiance units x m^2), ``(N, 3)`` float64
``radiance``      the pixel's linear radiance L, ``(N, 3)``
``solid_angle``   exact pixel solid angle dOmega (sr), ``(N,)``
``distance``      hit distance d from the probe centre (m), ``(N,)``
``pixels``        (row, column) of the source pixel, ``(N, 2)`` int64
================  ==========================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .annotations import Annotations, Layer

__all__ = ["VPLSet", "LayerResult", "DistantSource", "Reconstruction"]


@dataclass
class VPLSet:
    """Virtual point lights of one layer, one per selected pixel (see the
    module docstring for units)."""

    positions: np.ndarray
    normals: np.ndarray
    intensity: np.ndarray
    radiance: np.ndarray
    solid_angle: np.ndarray
    distance: np.ndarray
    pixels: np.ndarray

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @classmethod
    def empty(cls) -> VPLSet:
        z3 = np.zeros((0, 3))
        return cls(z3, z3.copy(), z3.copy(), z3.copy(), np.zeros(0), np.zeros(0),
                   np.zeros((0, 2), dtype=np.int64))

    def total_power(self) -> np.ndarray:
        """Radiant power (W-like units) per channel emitted by the set: a
        one-sided Lambertian point of intensity I emits ``pi I``."""
        return np.pi * self.intensity.sum(axis=0)


@dataclass
class LayerResult:
    """What one layer of the annotation became.

    ``selection`` is the layer's binary selection after the partition rule
    (the pixels it owns, ``(H, W)`` bool). ``local`` is the subset that became
    VPLs; ``missed`` counts owned pixels whose ray missed the primitive or hit
    beyond ``max_distance`` and went back to the distant part. ``geometry``
    holds the fitted primitive parameters recorded in the stage's schema
    (for example the vertical plane's normal, or an extrusion's wall distance
    per azimuth).
    """

    layer: Layer
    selection: np.ndarray
    local: np.ndarray
    vpls: VPLSet
    missed: int = 0
    geometry: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.layer.name

    @property
    def is_local(self) -> bool:
        return self.layer.primitive.is_local


@dataclass
class DistantSource:
    """A compact, very bright distant source (the sun) taken out of the probe.

    It becomes a DistantLight (``/EnvyDepth/Sun``, ``Sun1``, ...). Its pixels
    leave the dome and every local layer; the dome keeps, in their place, the
    sky around them (``fill``) and the source carries the rest.

    Attributes
    ----------
    direction : (3,) ndarray
        Unit vector from the probe toward the source, probe frame (+Y up).
    angle : float
        Angular diameter in degrees (``inputs:angle``).
    irradiance : (3,) ndarray
        Working-space RGB irradiance at normal incidence: the sum over its
        pixels of ``(L - fill) dOmega``.
    pixels : (H, W) bool ndarray or None
        The probe pixels it took (None when read back from a stage).
    fill : (N, 3) float32 ndarray or None
        The radiance the dome keeps at those pixels, in the order of
        ``np.nonzero(pixels)`` (``residual[pixels] = fill``): a source holds a
        few hundred pixels, not a probe-sized image.
    power_share : float
        Its share of the probe's luminance power (``L dOmega`` summed), 0..1.
    origin : str
        ``"detected"``, or how the annotation document declared it.
    """

    direction: np.ndarray
    angle: float
    irradiance: np.ndarray
    pixels: np.ndarray | None = None
    fill: np.ndarray | None = None
    power_share: float = 0.0
    origin: str = "detected"


@dataclass
class Reconstruction:
    """The whole extraction result.

    ``radiance`` is the probe in the working space, ``(H, W, 3)`` float32.
    ``residual`` is the distant part: the probe's radiance where no local layer
    produced a VPL and zero elsewhere (at a distant source's pixels, its fill).
    ``suns`` are the compact distant sources taken out of the probe. ``owner`` is ``(H, W)`` int: the index of
    the layer owning the pixel (after the partition), -1 for none.
    """

    annotations: Annotations
    radiance: np.ndarray
    residual: np.ndarray
    owner: np.ndarray
    layers: list[LayerResult]
    colorspace: str = "Linear Rec.709 (sRGB)"
    timings: dict = field(default_factory=dict)
    suns: list[DistantSource] = field(default_factory=list)

    @property
    def local_layers(self) -> list[LayerResult]:
        return [lr for lr in self.layers if lr.is_local]

    def vpl_count(self) -> int:
        return sum(len(lr.vpls) for lr in self.layers)
