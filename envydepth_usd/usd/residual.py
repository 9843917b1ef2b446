"""The names of the textures beside a stage, and their clean-up.

Every texture is named by a hash of its pixels: the distant residual
``<stem>_residual.<hash8>.exr`` and the emissive representation's filled
dome ``<stem>_filled.<hash8>.exr`` and layer radiances
``<stem>_emissive.<hash8>.exr`` (:mod:`.emissive`). So a new texture never
takes the name of one the previous stage uses: the writer
(:func:`.author.write_stage`) writes them beside the old ones and switches
by renaming the stage alone, then removes what no stage refers to any more
(docs/formats/output-stage.md, "The distant residual").
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

import numpy as np
from pxr import Sdf, Tf

from ..errors import InputError

__all__ = ["STAGE_EXTENSIONS", "TEXTURE_KINDS", "residual_digest", "residual_path_for",
           "texture_path_for", "is_residual_name", "same_residual", "referenced_assets",
           "remove_unreferenced_residuals"]

#: Stage file extensions and the USD file format each one means.
STAGE_EXTENSIONS = {".usda": "usda", ".usdc": "usdc", ".usd": "usdc"}
#: The kinds of texture a stage has beside it (``<stem>_<kind>.<hash8>.exr``).
TEXTURE_KINDS = ("residual", "filled", "emissive")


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
    return texture_path_for(stage_path, "residual", digest)


def texture_path_for(stage_path, kind: str, digest: str) -> Path:
    """A texture beside a stage: ``<stem>_<kind>.<digest>.exr``, ``kind`` one
    of :data:`TEXTURE_KINDS`."""
    if kind not in TEXTURE_KINDS:
        raise ValueError(f"no texture kind {kind!r}")
    stage_path = Path(stage_path)
    return stage_path.with_name(f"{stage_path.stem}_{kind}.{digest}.exr")


def _residual_re(stem: str):
    # Only the hashed names: the fixed ``<stem>_residual.exr`` of earlier
    # versions could be anything by now, so it is never removed.
    kinds = "|".join(TEXTURE_KINDS)
    return re.compile(rf"^{re.escape(stem)}_({kinds})\.[0-9a-f]{{8}}\.exr$")


def is_residual_name(stage_path, name: str) -> bool:
    """Whether ``name`` (a file name) is of the texture naming of this stage,
    ``<stem>_<kind>.<hash8>.exr`` (:data:`TEXTURE_KINDS`): a file the writer
    may create or remove."""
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


def referenced_assets(layer: Sdf.Layer) -> set[str]:
    """The file names of every asset path a layer's attribute defaults hold,
    in every variant (the dome's texture, the emissive materials')."""
    names = set()

    def visit(prim):
        for attr in prim.attributes:
            value = attr.default
            values = value if isinstance(value, Sdf.AssetPathArray) else [value]
            for v in values:
                if isinstance(v, Sdf.AssetPath) and v.path:
                    names.add(Path(v.path).name)
        for child in prim.nameChildren:
            visit(child)
        for vset in prim.variantSets:
            for variant in vset.variants.values():
                visit(variant.primSpec)

    for root in layer.rootPrims:
        visit(root)
    return names


def _referenced_files(stage_file: Path) -> set[str] | None:
    """The file names a stage refers to; None when it cannot be read (then
    nothing is removed)."""
    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(stage_file))
    except Tf.ErrorException:
        return None
    if layer is None:
        return None
    return referenced_assets(layer)


def remove_unreferenced_residuals(stage_path: Path, keep: set) -> None:
    """After the commit: remove the textures of ``stage_path``'s naming
    (:func:`is_residual_name`) that no stage of the same stem (``.usda``,
    ``.usdc``, ``.usd``) refers to, other than those in ``keep``. Best
    effort: errors are ignored."""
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
        names = _referenced_files(sibling)
        if names is None:
            return                          # unknown: remove nothing
        referenced |= names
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
