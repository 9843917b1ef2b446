"""Loading and validating the HDR lat-long environment probe.

A probe is a 2:1 equirectangular image on USD's DomeLight convention
(the formulas are in :mod:`.latlong`):
the top row is the +Y pole, the top-left pixel is latitude +pi/2, longitude
+pi, the centre column looks along +Z and ``u = 0.25`` along +X, with
``u = (column + 0.5) / W`` from the left and ``v = (row + 0.5) / H`` from the
top.

Reading converts the pixels into :data:`.colour.WORKING_SPACE` and checks
them; every problem is a :class:`.ProbeError` naming the file and the value
found, except negative pixels, which are clamped to 0, with an
:class:`.EnvyDepthWarning` unless they are mere compression noise (see
:data:`NEGATIVE_NOISE_FRACTION`).

The source colour space is, in order: the ``colorspace`` argument (the
annotation's ``probe_colorspace``); the file's ``oiio:ColorSpace`` (or
``colorInteropID``) metadata; :data:`.colour.DEFAULT_SOURCE_SPACE`. Metadata
that only says "linear" without naming primaries (``linear``, ``scene_linear``,
``default``, ...; see :data:`GENERIC_LINEAR_NAMES`) is read as the working
space, Rec.709 linear, which is what such files mean in practice; note that
OCIO would resolve ``scene_linear`` to the config's role (ACEScg in the studio
config), which is not what an image writer meant by it. Metadata naming no
colour space the config knows falls back to the default with a warning.
EXR ``chromaticities`` attributes are not consulted.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import colour, imagefile, latlong
from .errors import EnvyDepthWarning, InputError, ProbeError

__all__ = ["Probe", "read_probe", "probe_from_array", "write_probe_exr",
           "GENERIC_LINEAR_NAMES", "MIN_WIDTH", "MAX_RADIANCE", "LDR_FORMATS",
           "NEGATIVE_NOISE_FRACTION"]

#: Narrowest probe accepted (pixels); anything smaller cannot hold lighting.
MIN_WIDTH = 8

#: Brightest pixel accepted (any channel, in the working space). A VPL's
#: intensity is its radiance times a squared distance over a cosine; with the
#: lengths of :data:`.annotations.LENGTH_RANGE` this keeps every value of the
#: stage within float32. Real HDR probes stay far below (a sun in absolute
#: units is about 1e9).
MAX_RADIANCE = 1e20

#: Pixel formats (OpenImageIO names) of low dynamic range files: 8 bits per
#: channel cannot hold the brightness of light sources, so such a probe is
#: read with a warning.
LDR_FORMATS = frozenset({"uint8", "int8"})

#: Metadata colour space values that mean "linear, primaries unstated"; read as
#: the working space (compared case-insensitively).
GENERIC_LINEAR_NAMES = frozenset({"linear", "scene_linear", "scene-linear", "default",
                                  "rgb", "lin", "scenelinear"})

#: Negative values no deeper than this fraction of the probe's mean luminance
#: are clamped without a warning: they are the ringing of lossy compression
#: (every DWAB-compressed Blender studio-light HDRI has some, down to about
#: -0.004 for mean luminances of 0.14 to 1). Deeper ones are clamped too, with
#: an EnvyDepthWarning. ``Probe.clamped_negative`` counts both.
NEGATIVE_NOISE_FRACTION = 0.05

_FIXNAN_HINT = "oiiotool in.exr --fixnan box3 -o fixed.exr"


@dataclass(frozen=True, eq=False)
class Probe:
    """A validated lat-long probe in the working space.

    ``eq=False``: probes compare by identity (comparing pixel arrays
    element-wise has no single truth value). The radiance array is made
    read-only so that the frozen probe really does not change.

    Attributes
    ----------
    radiance : (H, W, 3) ndarray of float32
        Non-negative, finite radiance in :data:`.colour.WORKING_SPACE`.
    path : Path or None
        The file it was read from, if any.
    source_colorspace : str
        Canonical name of the colour space it was converted from.
    clamped_negative : int
        How many pixels had a negative channel clamped to 0.
    """

    radiance: np.ndarray
    path: Path | None
    source_colorspace: str
    clamped_negative: int = 0

    @property
    def height(self) -> int:
        """Rows ``H``."""
        return int(self.radiance.shape[0])

    @property
    def width(self) -> int:
        """Columns ``W = 2 H``."""
        return int(self.radiance.shape[1])

    @functools.cached_property
    def solid_angles(self) -> np.ndarray:
        """Solid angle of each pixel, ``(H, W)`` (:func:`.latlong.pixel_solid_angles`)."""
        return _read_only(latlong.pixel_solid_angles(self.height, self.width))

    @functools.cached_property
    def directions(self) -> np.ndarray:
        """Unit direction of each pixel centre, ``(H, W, 3)``
        (:func:`.latlong.pixel_directions`)."""
        return _read_only(latlong.pixel_directions(self.height, self.width))


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


# --------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------

def read_probe(path, colorspace: str | None = None) -> Probe:
    """Read and validate a lat-long probe from any file OpenImageIO reads.

    Parameters
    ----------
    path : str or Path
        EXR, HDR, float TIFF, ...
    colorspace : str, optional
        The pixels' colour space (name, alias or role), overriding the file's
        metadata; typically the annotation's ``probe_colorspace``.

    Returns
    -------
    Probe
        Converted to :data:`.colour.WORKING_SPACE`.

    Raises
    ------
    ProbeError
        Missing, unreadable or corrupt file; wrong channel count; not 2:1;
        narrower than :data:`MIN_WIDTH`; NaN or infinite pixels.
    InputError
        ``colorspace`` names no colour space of the OCIO config.

    Warns
    -----
    EnvyDepthWarning
        Negative pixels were clamped to 0, or the metadata names an unknown
        colour space and the default was assumed.
    """
    path = Path(path)
    where = str(path)
    # Resolve the explicit name first: a typo in the annotation should be
    # reported as such even when the file is bad too.
    explicit = (colour.resolve_colorspace(colorspace, "probe_colorspace")
                if colorspace is not None else None)
    try:
        pixels, meta = imagefile.read_image(path)
    except InputError as exc:
        raise ProbeError(exc.detail, exc.where or where) from exc
    rgb = _to_rgb(pixels, meta.get("oiio:channelnames"), where)
    source = explicit or _space_from_metadata(meta, where)
    probe = _validated(rgb, source, path, where, stacklevel=3)
    if meta.get("oiio:pixelformat") in LDR_FORMATS:
        warnings.warn(f"{where}: an 8-bit image cannot hold high dynamic range (light "
                      "sources are clipped at 1), so the lights will be too dim; use an "
                      "EXR or HDR probe", EnvyDepthWarning, stacklevel=2)
    return probe


def probe_from_array(rgb, source_colorspace: str = colour.WORKING_SPACE,
                     path=None) -> Probe:
    """Validate an in-memory lat-long image as a probe.

    Parameters
    ----------
    rgb : (H, W), (H, W, 1) or (H, W, C >= 3) array_like
        Pixels; grey is replicated to RGB, channels past the third ignored.
    source_colorspace : str
        Their colour space (name, alias or role).
    path : str or Path, optional
        Recorded on the probe and used in messages; ``"probe array"`` if None.

    Returns
    -------
    Probe
        A new probe; ``rgb`` itself is never modified or kept.

    Raises
    ------
    ProbeError, InputError, and warns EnvyDepthWarning
        As :func:`read_probe`.
    """
    path = Path(path) if path is not None else None
    where = str(path) if path is not None else "probe array"
    source = colour.resolve_colorspace(source_colorspace, "source_colorspace")
    arr = np.asarray(rgb)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3:
        raise ProbeError(f"expected an (H, W, 3) image array, got shape {arr.shape}", where)
    return _validated(_to_rgb(arr, None, where), source, path, where, stacklevel=3)


def write_probe_exr(path, rgb) -> None:
    """Write working-space radiance as a float EXR (tagged as the working
    space), atomically; see :func:`.imagefile.write_exr`."""
    imagefile.write_exr(path, rgb)


# --------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------

def _to_rgb(pixels: np.ndarray, channel_names, where: str) -> np.ndarray:
    """Three float32 channels from 1 (grey), 3 or more (first R, G, B)."""
    c = pixels.shape[2]
    if c == 1:
        return np.repeat(pixels.astype(np.float32), 3, axis=2)
    if c == 2:
        names = ",".join(channel_names) if channel_names else "2 channels"
        raise ProbeError(f"has 2 channels ({names}); a probe needs 1 (grey) or 3 or more "
                         "(RGB); save it as RGB", where)
    index = [0, 1, 2]
    if c > 3 and channel_names:
        # Prefer channels named R, G, B (also "layer.R") wherever they are.
        short = [str(n).rsplit(".", 1)[-1].upper() for n in channel_names]
        if all(k in short for k in "RGB"):
            index = [short.index(k) for k in "RGB"]
    return np.ascontiguousarray(pixels[:, :, index], dtype=np.float32)


def _space_from_metadata(meta: dict, where: str) -> str:
    """Source colour space from the file's metadata (see module docstring)."""
    unknown = []
    for key in ("oiio:ColorSpace", "colorInteropID"):
        value = meta.get(key)
        if not isinstance(value, str) or not value.strip():
            continue
        value = value.strip()
        if value.lower() in GENERIC_LINEAR_NAMES:
            return colour.resolve_colorspace(colour.WORKING_SPACE)
        try:
            return colour.resolve_colorspace(value)
        except InputError:
            unknown.append(f"{key}={value!r}")
    if unknown:
        # stacklevel 3: this helper, read_probe, then read_probe's caller.
        warnings.warn(f"{where}: metadata {', '.join(unknown)} names no colour space of the "
                      f"OCIO config; assuming {colour.DEFAULT_SOURCE_SPACE!r} (give "
                      "probe_colorspace to say otherwise)", EnvyDepthWarning, stacklevel=3)
    return colour.resolve_colorspace(colour.DEFAULT_SOURCE_SPACE)


def _validated(rgb: np.ndarray, source: str, path: Path | None, where: str,
               stacklevel: int) -> Probe:
    """Check shape and values, convert to the working space, clamp negatives."""
    h, w = rgb.shape[:2]
    if w < MIN_WIDTH or h < MIN_WIDTH // 2:
        raise ProbeError(f"image is {w}x{h}, too small for a probe; use at least "
                         f"{MIN_WIDTH}x{MIN_WIDTH // 2}", where)
    if w != 2 * h:
        # Two 2:1 sizes near this one: keep the height, or keep the width
        # (made even).
        options = [f"{2 * h}x{h}"]
        w2 = w - w % 2
        if w2 >= MIN_WIDTH and w2 != 2 * h:
            options.append(f"{w2}x{w2 // 2}")
        raise ProbeError(f"image is {w}x{h} (width x height) but a lat-long probe must be 2:1; "
                         f"resample or crop it to {' or '.join(options)}", where)
    _check_finite(rgb, where, "")
    radiance = colour.to_working(rgb, source)
    # A finite value can still overflow float32 in a gamut conversion.
    _check_finite(radiance, where, f" after conversion from {source!r}")
    _check_range(radiance, where)

    # Negatives (bad files, ringing of lossy compression, or out-of-gamut
    # colours after the conversion) are not radiance: clamp them.
    clamped = int(np.count_nonzero((radiance < 0.0).any(axis=2)))
    if clamped:
        worst = float(radiance.min())
        np.maximum(radiance, 0.0, out=radiance)
        # Only warn when they are more than noise (see NEGATIVE_NOISE_FRACTION).
        noise = NEGATIVE_NOISE_FRACTION * float(np.mean(colour.luminance(radiance)))
        if -worst > noise:
            warnings.warn(f"{where}: {clamped} pixel(s) had negative values (most negative "
                          f"{worst:.6g}); clamped to 0", EnvyDepthWarning,
                          stacklevel=stacklevel)
    return Probe(radiance=_read_only(radiance), path=path, source_colorspace=source,
                 clamped_negative=clamped)


def _check_range(radiance: np.ndarray, where: str) -> None:
    """Refuse pixels brighter than :data:`MAX_RADIANCE` and a probe with no
    light at all (every pixel zero or negative): neither can be lit from."""
    peak = float(radiance.max())
    if peak > float(np.float32(MAX_RADIANCE)):
        row, col = (int(i) for i in np.unravel_index(int(np.argmax(radiance.max(axis=2))),
                                                     radiance.shape[:2]))
        raise ProbeError(f"pixel values up to {peak:.3g} (first at row {row}, column {col}) "
                         f"are beyond the {MAX_RADIANCE:.0e} accepted; scale the probe's "
                         "exposure down or fix the pixel", where)
    if not peak > 0.0:
        raise ProbeError("every pixel is black (no light to reconstruct); is this the "
                         "right image?", where)


def _check_finite(rgb: np.ndarray, where: str, context: str) -> None:
    bad = ~np.isfinite(rgb).all(axis=2)
    count = int(np.count_nonzero(bad))
    if count:
        row, col = (int(i) for i in np.argwhere(bad)[0])
        raise ProbeError(f"{count} pixel(s) are NaN or infinite{context} (first at row {row}, "
                         f"column {col}); fix the file, e.g. `{_FIXNAN_HINT}`", where)
