"""Image files through OpenImageIO: the only module that calls OIIO.

Reading validates nothing about probes (see :mod:`.probe`); it returns the
pixels as float32 and the file's metadata. Writing is atomic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .errors import InputError

__all__ = ["read_image", "image_size", "write_exr", "write_png", "draw_text"]


def _check_is_file(path: Path) -> None:
    if path.is_dir():
        raise InputError("is a folder, not an image file; give the path of the image",
                         str(path))
    if not path.is_file():
        raise InputError("image file not found; check the path", str(path))


def read_image(path):
    """Read any image OpenImageIO reads as float32 ``(H, W, C)`` plus its
    metadata as a dict ``{name: value}``.

    Raises
    ------
    InputError
        If the file is missing or OpenImageIO cannot decode it.
    """
    import OpenImageIO as oiio

    path = Path(path)
    inp = _open_input(path)
    try:
        spec = inp.spec()
        pixels = inp.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT)
        if pixels is None or getattr(pixels, "size", 0) == 0:
            msg = inp.geterror() or oiio.geterror() or "no pixels"
            raise InputError(f"cannot read its pixels; the file may be truncated or corrupt ({msg.strip()})",
                             str(path))
        meta = {a.name: a.value for a in spec.extra_attribs}
        meta["oiio:channelnames"] = list(spec.channelnames)
        meta["oiio:pixelformat"] = str(spec.format)         # "uint8", "half", "float"
    finally:
        inp.close()
    arr = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
    return arr, meta


def image_size(path) -> tuple[int, int]:
    """``(height, width)`` of an image from its header, without its pixels.

    Raises
    ------
    InputError
        As :func:`read_image`.
    """
    inp = _open_input(Path(path))
    try:
        spec = inp.spec()
        return int(spec.height), int(spec.width)
    finally:
        inp.close()


def _open_input(path: Path):
    """An open OpenImageIO ImageInput for ``path``; an InputError names the
    file when it is missing or not an image."""
    import OpenImageIO as oiio

    _check_is_file(path)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        msg = oiio.geterror() or "unknown format"
        raise InputError(f"OpenImageIO cannot open it as an image ({msg.strip()})", str(path))
    return inp


def _write(path, array: np.ndarray, fmt, attrs: dict | None = None, compression=None):
    import OpenImageIO as oiio

    array = np.ascontiguousarray(array)
    if array.ndim == 2:
        array = array[:, :, None]
    h, w, c = array.shape
    with atomic_path(path) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None:
            raise InputError(f"OpenImageIO cannot write this file type ({oiio.geterror().strip()})",
                             str(path))
        spec = oiio.ImageSpec(w, h, c, fmt)
        if c == 3:
            spec.channelnames = ("R", "G", "B")
        elif c == 4:
            spec.channelnames = ("R", "G", "B", "A")
        if compression:
            spec.attribute("compression", compression)
        for k, v in (attrs or {}).items():
            spec.attribute(k, v)
        if not out.open(str(tmp), spec):
            raise InputError(f"cannot write ({out.geterror().strip()})", str(path))
        ok = out.write_image(array)
        out.close()
        if not ok:
            raise InputError(f"writing failed ({out.geterror().strip()})", str(path))


def write_exr(path, rgb: np.ndarray, colorspace: str | None = "lin_rec709_scene"):
    """Write a float32 scene-linear image as EXR (zip compression), atomically,
    tagging ``oiio:ColorSpace`` so other tools know the space."""
    import OpenImageIO as oiio
    attrs = {"oiio:ColorSpace": colorspace} if colorspace else {}
    _write(path, np.asarray(rgb, dtype=np.float32), oiio.FLOAT, attrs, compression="zip")


def write_png(path, rgb8: np.ndarray):
    """Write an 8-bit display-referred image (uint8 ``(H, W, 3|4)``) as PNG."""
    import OpenImageIO as oiio
    _write(path, np.asarray(rgb8, dtype=np.uint8), oiio.UINT8)


def draw_text(rgb8: np.ndarray, text: str, x: int, y: int, size: int = 14,
              colour=(255, 255, 255)) -> np.ndarray:
    """A copy of an 8-bit image with ``text`` drawn at (x, y) (the baseline's
    left end) in OpenImageIO's built-in font (``ImageBufAlgo.render_text``).
    Returns the image unchanged if OIIO has no font to draw with."""
    import OpenImageIO as oiio
    img = np.ascontiguousarray(np.asarray(rgb8, dtype=np.uint8))
    h, w, c = img.shape
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, c, oiio.UINT8))
    buf.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, c), img)
    ok = oiio.ImageBufAlgo.render_text(buf, int(x), int(y), text, int(size),
                                       textcolor=tuple(v / 255.0 for v in colour[:c]))
    if not ok:
        oiio.geterror()          # clear it: a missing font only loses the label
        return img
    return np.asarray(buf.get_pixels(oiio.UINT8)).reshape(h, w, c)
