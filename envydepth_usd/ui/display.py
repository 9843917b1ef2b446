"""The probe as the screen shows it: exposure, Reinhard, an OCIO view.

Display pipeline: scene-linear working-space radiance, times ``2**exposure``
(applied to Reinhard's key when the operator is on, since the operator
divides by the log-average luminance and would cancel a plain scale; see
:func:`~envydepth_usd.colour.tonemapped_preview`), then optionally Reinhard's
photographic operator (the paper's), then the active OCIO config's
display/view transform. With Reinhard on, the default view is
``Un-tone-mapped`` (just the display's encoding), so the image is not tone
mapped twice; any view of the config can be picked.
"""

from __future__ import annotations

import numpy as np

from .. import colour
from ..latlong import pixel_solid_angles

__all__ = ["displays", "views", "default_display", "default_view", "display_image",
           "MAX_DISPLAY_WIDTH"]

#: The screen image is decimated to at most this width (the overlay and the
#: strokes stay exact; only the picture is coarser).
MAX_DISPLAY_WIDTH = 2048

_PLAIN_VIEWS = ("Un-tone-mapped", "Raw")


def displays() -> list[str]:
    return list(colour.get_config().getDisplays())


def default_display() -> str:
    return colour.get_config().getDefaultDisplay()


def views(display: str) -> list[str]:
    return list(colour.get_config().getViews(display))


def default_view(display: str, reinhard: bool = True) -> str:
    """``Un-tone-mapped`` when Reinhard already tone maps, else the config's default."""
    config = colour.get_config()
    if reinhard:
        names = views(display)
        for v in _PLAIN_VIEWS[:1]:
            if v in names:
                return v
    return config.getDefaultView(display)


def decimate(radiance: np.ndarray, max_width: int = MAX_DISPLAY_WIDTH) -> np.ndarray:
    """Box-average a probe down by an integer factor to at most ``max_width``."""
    h, w = radiance.shape[:2]
    f = int(np.ceil(w / max_width))
    if f <= 1:
        return radiance
    h2, w2 = h // f, w // f
    r = radiance[:h2 * f, :w2 * f].reshape(h2, f, w2, f, 3)
    return r.mean(axis=(1, 3), dtype=np.float32)


def display_image(radiance, exposure: float = 0.0, display: str | None = None,
                  view: str | None = None, reinhard: bool = True) -> np.ndarray:
    """8-bit RGB for the screen.

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
        Working-space radiance.
    exposure : float
        Stops.
    display, view : str, optional
        OCIO display and view (default: the config's display and
        :func:`default_view`).
    reinhard : bool
        Apply Reinhard's operator before the view.

    Returns
    -------
    (H', W', 3) ndarray of uint8, contiguous
        At most :data:`MAX_DISPLAY_WIDTH` wide.
    """
    import PyOpenColorIO as ocio

    rad = decimate(np.asarray(radiance, dtype=np.float32))
    h, w = rad.shape[:2]
    if reinhard:
        lin = colour.reinhard_tonemap(rad, key=0.18 * 2.0 ** float(exposure),
                                      solid_angle=pixel_solid_angles(h, w))
    else:
        lin = rad * np.float32(2.0 ** float(exposure))
    display = display or default_display()
    view = view or default_view(display, reinhard)
    config = colour.get_config()
    t = ocio.DisplayViewTransform(src=colour.working_space_name(config), display=display, view=view)
    out = np.ascontiguousarray(lin, dtype=np.float32)
    config.getProcessor(t).getDefaultCPUProcessor().applyRGB(out)
    return np.ascontiguousarray(np.rint(np.clip(out, 0.0, 1.0) * 255.0).astype(np.uint8))
