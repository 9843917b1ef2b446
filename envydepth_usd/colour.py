"""Colour management through OpenColorIO, and the tone mapping of previews.

All radiance inside the package is in :data:`WORKING_SPACE`: scene-linear,
Rec.709 primaries, D65 white ("Linear Rec.709 (sRGB)" in the OCIO studio
config, alias ``lin_rec709_scene``). Probes are converted into it on reading
(:mod:`.probe`); PNG previews leave it through :func:`tonemapped_preview`.

The OCIO config is the one named by ``$OCIO`` if set, else the built-in
``studio-config-latest``. Colour space names may be given by name, alias or
role, as OCIO resolves them (so ``"lin_srgb"``, ``"acescg"`` and
``"ACES - ACEScg"`` all work).

All functions are pure: they never modify their inputs.
"""

from __future__ import annotations

import functools
import os

import numpy as np

from .errors import InputError

__all__ = ["WORKING_SPACE", "DEFAULT_SOURCE_SPACE", "DISPLAY_SPACE", "XYZ_SPACE",
           "REC709_LUMINANCE", "get_config", "resolve_colorspace", "to_working", "working_space_name",
           "convert", "luminance_weights", "luminance", "log_average_luminance",
           "reinhard_tonemap", "display_encode", "tonemapped_preview"]

#: The documented working space: scene-linear Rec.709 primaries, D65 white.
WORKING_SPACE = "Linear Rec.709 (sRGB)"

#: Assumed for probes whose file says nothing usable about their colour space
#: (the de-facto meaning of an untagged float EXR / HDR file).
DEFAULT_SOURCE_SPACE = "Linear Rec.709 (sRGB)"

#: Display encoding of PNG previews: the piecewise sRGB curve (IEC 61966-2-1).
DISPLAY_SPACE = "sRGB Encoded Rec.709 (sRGB)"

#: Scene-referred CIE XYZ (D65) used to derive luminance weights.
XYZ_SPACE = "CIE XYZ-D65 - Scene-referred"

#: ITU-R BT.709 luminance coefficients: the fallback when the config has no
#: :data:`XYZ_SPACE`, and the independent truth the tests compare against.
REC709_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])

#: Offset in the log-average luminance (Reinhard et al. 2002, eq. 1) so black
#: pixels do not send the log to -inf.
_LOG_DELTA = 1e-6


# --------------------------------------------------------------------------
# Config and names
# --------------------------------------------------------------------------

@functools.lru_cache(maxsize=8)
def _load_config(ocio_env: str | None):
    """Load (once per ``$OCIO`` value) the config; see :func:`get_config`."""
    import PyOpenColorIO as ocio

    if not ocio_env:
        return ocio.Config.CreateFromBuiltinConfig("studio-config-latest")
    try:
        config = ocio.Config.CreateFromFile(ocio_env)
        config.validate()
    except Exception as exc:  # OCIO raises its own Exception subclasses
        raise InputError(
            f"$OCIO names an OpenColorIO config that cannot be loaded ({str(exc).strip()}); "
            "fix the file or unset $OCIO to use the built-in studio config",
            f"$OCIO={ocio_env}") from exc
    return config


def get_config():
    """The OpenColorIO config in use.

    Returns
    -------
    PyOpenColorIO.Config
        The config at ``$OCIO`` if that variable is set and non-empty, else the
        built-in ``studio-config-latest``. Cached per ``$OCIO`` value; call
        ``get_config.cache_clear()`` to reload.

    Raises
    ------
    InputError
        If ``$OCIO`` is set but the file cannot be loaded; names ``$OCIO`` and
        the path.
    """
    return _load_config(os.environ.get("OCIO") or None)


def _cache_clear():
    _load_config.cache_clear()
    _cpu_processor.cache_clear()
    _luminance_weights.cache_clear()


get_config.cache_clear = _cache_clear


def resolve_colorspace(name: str, where: str | None = None) -> str:
    """Canonical name of a colour space given by name, alias or role.

    Parameters
    ----------
    name : str
        E.g. ``"ACEScg"``, ``"lin_srgb"``, ``"lin_ap1_scene"`` (case does not
        matter, as in OCIO).
    where : str, optional
        Where the name came from (a field such as ``"probe_colorspace"``, or a
        file), for the error message.

    Returns
    -------
    str
        The colour space's name in the config.

    Raises
    ------
    InputError
        If the config knows no such colour space; the message names the value
        and lists a few valid names.
    """
    config = get_config()
    cs = config.getColorSpace(str(name)) if name is not None else None
    if cs is None:
        raise InputError(f"unknown colour space {name!r}; use a name or alias from the OCIO "
                         f"config, e.g. {_examples(config)}", where)
    return cs.getName()


def _examples(config) -> str:
    """A few valid colour space names for error messages."""
    names = list(config.getColorSpaceNames())
    wanted = [WORKING_SPACE, "ACEScg", "ACES2065-1", "Linear Rec.2020", "Linear P3-D65",
              DISPLAY_SPACE]
    chosen = [n for n in wanted if n in names] or names[:5]
    return ", ".join(repr(n) for n in chosen)


def working_space_name(config=None) -> str:
    """:data:`WORKING_SPACE` as the config spells it (a custom ``$OCIO`` config
    may know it only by an alias)."""
    config = config or get_config()
    for candidate in (WORKING_SPACE, "lin_rec709_scene", "lin_rec709", "lin_srgb"):
        cs = config.getColorSpace(candidate)
        if cs is not None:
            return cs.getName()
    raise InputError(f"the OpenColorIO config has no {WORKING_SPACE!r} colour space (alias "
                     "lin_rec709_scene), the working space; use a config that has it",
                     f"$OCIO={os.environ.get('OCIO', '')}")


# --------------------------------------------------------------------------
# Conversions
# --------------------------------------------------------------------------

@functools.lru_cache(maxsize=64)
def _cpu_processor(ocio_env: str | None, src: str, dst: str):
    # Keyed on $OCIO too, so a different config never reuses a processor.
    return get_config().getProcessor(src, dst).getDefaultCPUProcessor()


def convert(rgb, source_space: str, target_space: str) -> np.ndarray:
    """Convert RGB between two colour spaces of the config.

    Parameters
    ----------
    rgb : (..., 3) array_like
        Pixels; converted in float32.
    source_space, target_space : str
        Names, aliases or roles (see :func:`resolve_colorspace`).

    Returns
    -------
    (..., 3) ndarray of float32
        A new array; the input is never modified.
    """
    src = resolve_colorspace(source_space, "source colour space")
    dst = resolve_colorspace(target_space, "target colour space")
    # np.array copies: OCIO's applyRGB works in place on a contiguous buffer.
    out = np.array(rgb, dtype=np.float32, order="C", copy=True)
    if out.shape[-1:] != (3,):
        raise ValueError(f"expected (..., 3) RGB pixels, got shape {out.shape}")
    if src != dst and out.size:
        _cpu_processor(os.environ.get("OCIO") or None, src, dst).applyRGB(out)
    return out


def to_working(rgb, source_space: str) -> np.ndarray:
    """Convert ``(H, W, 3)`` float pixels from ``source_space`` into
    :data:`WORKING_SPACE` with OCIO's CPU processor.

    Parameters
    ----------
    rgb : (..., 3) array_like
        Pixels in ``source_space``.
    source_space : str
        Name, alias or role of their colour space.

    Returns
    -------
    (..., 3) ndarray of float32
        A new array (a plain copy when the space already is the working space).
    """
    return convert(rgb, source_space, working_space_name())


@functools.lru_cache(maxsize=16)
def _luminance_weights(ocio_env: str | None, space: str) -> tuple:
    config = get_config()
    xyz = config.getColorSpace(XYZ_SPACE)
    if xyz is not None:
        # Rows are the space's three primaries; XYZ's Y column is their luminance.
        primaries = convert(np.eye(3), space, xyz.getName()).astype(np.float64)
        w = primaries[:, 1]
    else:
        # No XYZ in a custom config: Rec.709 weights applied after converting the
        # primaries to the working space (exact for the working space itself).
        primaries = convert(np.eye(3), space, working_space_name(config)).astype(np.float64)
        w = primaries @ REC709_LUMINANCE
    # Normalise so that the space's white (1, 1, 1) has luminance exactly 1.
    return tuple(w / w.sum())


def luminance_weights(space: str = WORKING_SPACE) -> np.ndarray:
    """Relative luminance (CIE Y) weights of a linear RGB space.

    Derived from the config: the space's three primaries are converted to
    :data:`XYZ_SPACE` and their Y values taken (for the working space this
    gives the BT.709 coefficients 0.2126, 0.7152, 0.0722 to 4 digits). If the
    config has no such XYZ space the primaries are converted to the working
    space and weighted with :data:`REC709_LUMINANCE`. Normalised to sum to 1.

    Parameters
    ----------
    space : str, optional
        A scene-linear colour space; default :data:`WORKING_SPACE`.

    Returns
    -------
    (3,) ndarray of float64
    """
    name = resolve_colorspace(space, "luminance colour space")
    return np.array(_luminance_weights(os.environ.get("OCIO") or None, name))


def luminance(rgb, weights=None) -> np.ndarray:
    """Relative luminance of RGB pixels.

    Parameters
    ----------
    rgb : (..., 3) array_like
        Scene-linear pixels in :data:`WORKING_SPACE`.
    weights : (3,) array_like, optional
        Default :func:`luminance_weights` of the working space.

    Returns
    -------
    (...,) ndarray
        Float32 for float32 input, else float64.
    """
    rgb = np.asarray(rgb)
    w = luminance_weights() if weights is None else np.asarray(weights, dtype=np.float64)
    dtype = np.float32 if rgb.dtype == np.float32 else np.float64
    return (rgb @ w.astype(dtype)).astype(dtype, copy=False)


# --------------------------------------------------------------------------
# Tone mapping and display
# --------------------------------------------------------------------------

def log_average_luminance(y, solid_angle=None, delta: float = _LOG_DELTA) -> float:
    """Log-average ("key") luminance ``exp(mean(log(delta + Y)))``.

    Parameters
    ----------
    y : (H, W) array_like
        Luminance; negative values count as 0.
    solid_angle : (H, W) array_like, optional
        Per-pixel weights (e.g. :func:`.latlong.pixel_solid_angles`) so that a
        lat-long map's over-sampled poles count by the area they cover.
    delta : float
        Offset that keeps black pixels finite.

    Returns
    -------
    float
    """
    logs = np.log(delta + np.maximum(np.asarray(y, dtype=np.float64), 0.0))
    if solid_angle is None:
        return float(np.exp(np.mean(logs)))
    w = np.broadcast_to(np.asarray(solid_angle, dtype=np.float64), logs.shape)
    return float(np.exp(np.sum(w * logs) / np.sum(w)))


def reinhard_tonemap(rgb, key: float = 0.18, white: float | None = None, weights=None,
                     solid_angle=None) -> np.ndarray:
    """Reinhard et al. 2002 photographic global tone-mapping operator.

    With ``Lw_bar`` the log-average luminance (:func:`log_average_luminance`),
    ``Lm = key / Lw_bar * Y`` and ``Ld = Lm (1 + Lm / white**2) / (1 + Lm)``
    (``Ld = Lm / (1 + Lm)`` when ``white`` is None, i.e. infinite); each pixel is
    scaled by ``Ld / Y``, keeping its chromaticity.

    Parameters
    ----------
    rgb : (H, W, 3) array_like
        Scene-linear pixels.
    key : float
        Target middle grey ("key value" a).
    white : float, optional
        Smallest scaled luminance ``Lm`` mapped to 1; None for no burn-out.
    weights : (3,) array_like, optional
        Luminance weights; default :func:`luminance_weights`.
    solid_angle : (H, W) array_like, optional
        Per-pixel weights of the log average, so lat-long poles do not dominate.

    Returns
    -------
    (H, W, 3) ndarray of float32
        Display-linear values, mostly in [0, 1]; 0 where ``Y <= 0``.
    """
    rgb = np.asarray(rgb, dtype=np.float32)
    y = luminance(rgb, weights).astype(np.float64)
    lw_bar = log_average_luminance(y, solid_angle)
    lm = (key / lw_bar) * np.maximum(y, 0.0)
    if white is None:
        ld = lm / (1.0 + lm)
    else:
        ld = lm * (1.0 + lm / (float(white) ** 2)) / (1.0 + lm)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(y > 0.0, ld / y, 0.0)
    return (rgb * scale[..., None]).astype(np.float32)


def display_encode(rgb_display_linear) -> np.ndarray:
    """Encode display-linear Rec.709 values for an sRGB display as 8 bits.

    Clips to [0, 1], applies the sRGB curve via OCIO (:data:`WORKING_SPACE` to
    :data:`DISPLAY_SPACE`), clips again and rounds.

    Parameters
    ----------
    rgb_display_linear : (H, W, 3) array_like

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    # Clip first: OCIO's curve mirrors negatives and extends past 1.
    linear = np.clip(np.asarray(rgb_display_linear, dtype=np.float32), 0.0, 1.0)
    config = get_config()
    target = DISPLAY_SPACE if config.getColorSpace(DISPLAY_SPACE) is not None else None
    if target is not None:
        encoded = convert(linear, working_space_name(config), target)
    else:  # custom config without it: the IEC 61966-2-1 curve by hand
        encoded = np.where(linear <= 0.0031308, 12.92 * linear,
                           1.055 * np.power(linear, 1.0 / 2.4) - 0.055)
    return np.rint(np.clip(encoded, 0.0, 1.0) * 255.0).astype(np.uint8)


def tonemapped_preview(rgb, exposure: float = 0.0, solid_angle=None) -> np.ndarray:
    """8-bit sRGB preview of a scene-linear image, as PNG previews use.

    Parameters
    ----------
    rgb : (H, W, 3) array_like
        Scene-linear pixels in :data:`WORKING_SPACE`.
    exposure : float
        Stops of exposure, a scale of ``2**exposure``. Reinhard's operator
        divides by the log-average luminance, which would cancel a scale of the
        input, so the scale is applied to the key instead (``Lm`` is scaled by
        ``2**exposure``, the same as exposing the normalised image).
    solid_angle : (H, W) array_like, optional
        Per-pixel weights for the log average (lat-long maps).

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    key = 0.18 * 2.0 ** float(exposure)
    return display_encode(reinhard_tonemap(rgb, key=key, solid_angle=solid_angle))
