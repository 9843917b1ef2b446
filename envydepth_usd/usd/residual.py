"""The distant residual's file name and its clean-up.

The residual is named by a hash of its pixels, ``<stem>_residual.<hash8>.exr``,
so a new residual never takes the name of the one the previous stage uses:
the writer (:func:`.author.write_stage`) writes it beside the old one and
switches the pair by renaming the stage alone, then removes what no stage
refers to any more (docs/formats/output-stage.md, "The distant residual").
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

import numpy as np
from pxr import Sdf, Tf

from ..errors import InputError

__all__ = ["STAGE_EXTENSIONS", "TEXTURE_ATTRIBUTE", "residual_digest", "residual_path_for",
           "is_residual_name", "same_residual", "remove_unreferenced_residuals"]

#: Stage file extensions and the USD file format each one means.
STAGE_EXTENSIONS = {".usda": "usda", ".usdc": "usdc", ".usd": "usdc"}
#: The DomeLight attribute that names the residual.
TEXTURE_ATTRIBUTE = Sdf.Path("/EnvyDepth/Distant.inputs:texture:file")


def residual_digest(pixels: np.ndarray, colorspace: str | None = None) -> str:
    """The residual's content hash: the first 8 hex digits of the SHA-256 of
    its shape, colour space and float32 pixels (not of the EXR bytes, which
    carry a date)."""
    pixels = np.ascontiguousarray(pixels, dtype=np.float32)
    h = hashlib.sha256(f"{pixels.shape}|{colorspace}|".encode())
    h.update(memoryview(pixels).cast("B"))
    return h.hexdigest()[:8]


def residual_path_for(stage_path, digest: str) -> Path:
    """The residual EXR beside a stage: ``<stem>_residual.<digest>.exr``."""
    stage_path = Path(stage_path)
    return stage_path.with_name(f"{stage_path.stem}_residual.{digest}.exr")


def _residual_re(stem: str):
    # Only the hashed name: the fixed ``<stem>_residual.exr`` of earlier
    # versions could be anything by now, so it is never removed.
    return re.compile(rf"^{re.escape(stem)}_residual\.[0-9a-f]{{8}}\.exr$")


def is_residual_name(stage_path, name: str) -> bool:
    """Whether ``name`` (a file name) is of the residual naming of this stage,
    ``<stem>_residual.<hash8>.exr``: a file the writer may create or remove."""
    return _residual_re(Path(stage_path).stem).match(name) is not None


def same_residual(path: Path, pixels: np.ndarray, colorspace) -> bool:
    """Whether ``path`` already holds exactly these pixels (then it is kept
    as is: the old stage may be using it)."""
    if not path.is_file():
        return False
    from ..imagefile import read_image
    try:
        old, _ = read_image(path)
    except InputError:
        return False
    return old.shape == pixels.shape and np.array_equal(old, pixels)


def _referenced_residual(stage_file: Path) -> str | None:
    """The file name a stage's DomeLight refers to; "" when the file is no
    EnvyDepth stage, None when it cannot be read (then nothing is removed)."""
    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(stage_file))
    except Tf.ErrorException:
        return None
    if layer is None:
        return None
    spec = layer.GetAttributeAtPath(TEXTURE_ATTRIBUTE)
    value = spec.default if spec else None
    return Path(value.path).name if isinstance(value, Sdf.AssetPath) and value.path else ""


def remove_unreferenced_residuals(stage_path: Path, keep: set) -> None:
    """After the commit: remove the residuals of ``stage_path``'s naming that
    no stage of the same stem (``.usda``, ``.usdc``, ``.usd``) refers to,
    other than those in ``keep``. Best effort: errors are ignored."""
    folder = stage_path.parent
    pattern = _residual_re(stage_path.stem)
    try:
        candidates = [Path(e.path) for e in os.scandir(folder)
                      if pattern.match(e.name) and e.is_file(follow_symlinks=False)]
    except OSError:
        return
    if not candidates:
        return
    referenced = set()
    for ext in STAGE_EXTENSIONS:
        sibling = stage_path.with_suffix(ext)
        if sibling.name == stage_path.name or not sibling.is_file():
            continue
        name = _referenced_residual(sibling)
        if name is None:
            return                          # unknown: remove nothing
        referenced.add(name)
    for c in candidates:
        if c.name in referenced or any(_same_file(c, k) for k in keep):
            continue
        try:
            c.unlink()
        except OSError:
            pass


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return Path(os.path.abspath(a)) == Path(os.path.abspath(b))
