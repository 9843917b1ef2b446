"""The emissive representation's dataclasses and their composition.

Frame and units are :mod:`envydepth_usd.reconstruction`'s: the probe centre
at the origin, +Y up, metres, radiance in the working colour space.

Texture coordinates follow the DomeLight lat-long convention, with USD's
``st`` origin at the image's lower-left corner: the lattice corner between
pixel rows ``r - 1`` and ``r`` and columns ``c - 1`` and ``c`` (``0 <= r <= H``,
``0 <= c <= W``) has ``s = c / W`` and ``t = 1 - r / H``. The corners of column
``W`` are separate vertices from those of column 0 (``s = 1`` against ``s = 0``)
so no face's ``st`` jumps across the seam. A face touching a pole is a
triangle whose pole vertex is its own, at the pole's ``t`` (1 or 0) and the
middle of the face's ``s`` range. With a lattice of ``L`` pixels a cell, the
corners are those of rows and columns ``0, L, 2L, ...`` and the last.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

__all__ = ["EmissiveSurface", "EmissiveRepresentation", "emissive_representation"]


@dataclass
class EmissiveSurface:
    """One local layer's emissive proxy.

    Attributes
    ----------
    name : str
        The layer's name (as in the annotation document).
    points : (V, 3) float64 ndarray
        Mesh vertices, probe frame: on the layer's primitive, except at the
        lattice corners it shares with another layer's mesh, welded to one
        point on the corner's ray (:mod:`.weld`).
    st : (V, 2) float32 ndarray
        Each vertex's lat-long texture coordinate (module docstring).
    face_vertex_counts : (F,) int32 ndarray
        3 or 4 per face.
    face_vertex_indices : (sum(face_vertex_counts),) int32 ndarray
        Wound so that each face's right-handed normal faces the probe centre.
    pixels : (H, W) bool ndarray
        The probe pixels the mesh covers, seen from the probe centre: the
        dome's pixels behind it are invented (:mod:`.fill`).
    texture : (H, W, 3) float32 ndarray
        The layer's radiance: the probe's at ``pixels``, extended beyond
        them so that a renderer's texture filtering at the border reads the
        layer's own radiance (never black, never another layer's).
    lattice : int
        Pixels per side of a mesh cell (1: a vertex at every pixel corner).
    """

    name: str
    points: np.ndarray
    st: np.ndarray
    face_vertex_counts: np.ndarray
    face_vertex_indices: np.ndarray
    pixels: np.ndarray
    texture: np.ndarray
    lattice: int = 1


@dataclass
class EmissiveRepresentation:
    """The whole stage's emissive representation.

    Attributes
    ----------
    surfaces : list of EmissiveSurface
        One per local layer that covers at least one pixel, in document order.
    dome : (H, W, 3) float32 ndarray
        The distant part for this representation: the probe's radiance where
        no surface covers the pixel (a distant source's pixels hold its fill,
        as in the ``lights`` residual), and an invented background where one
        does.
    filled : (H, W) bool ndarray
        The dome pixels whose radiance is invented (the union of the
        surfaces' ``pixels``).
    """

    surfaces: list[EmissiveSurface]
    dome: np.ndarray
    filled: np.ndarray


def emissive_representation(recon, *, lattice: int | None = None,
                            weld: str | None = "nearest") -> EmissiveRepresentation:
    """The emissive representation of a reconstruction.

    Parameters
    ----------
    recon : Reconstruction
        The extraction result (:func:`envydepth_usd.pipeline.extract`).
    lattice : int, optional
        Pixels per mesh cell side; by default
        :func:`~.mesh.default_lattice` (1 up to 1024x512).
    weld : {"nearest", "farthest"} or None
        How the layers' meshes are welded where they meet
        (:func:`~.weld.weld_corners`: one vertex on each shared corner's
        ray, the nearest of the layers' hits by default); None leaves every
        vertex on its own primitive and cracks between the layers.

    Returns
    -------
    EmissiveRepresentation
    """
    from .fill import fill_dome
    from .mesh import cells_mesh, default_lattice, layer_cells
    from .texture import layer_texture
    from .weld import weld_corners

    radiance = np.asarray(recon.radiance, dtype=np.float32)
    h, w = radiance.shape[:2]
    lattice = default_lattice(h, w) if lattice is None else int(lattice)
    by_name = {lr.name: lr for lr in recon.layers}
    names, cells = [], []
    for lr in recon.local_layers:
        if not lr.local.any():
            continue
        ref = None
        if lr.layer.primitive.type == "extrusion":
            ref = by_name[lr.layer.primitive.params["reference"]].selection
        c = layer_cells(lr, h, w, lattice, reference_selection=ref)
        if c.cells.any():
            names.append(lr.name)
            cells.append(c)
    covered = np.zeros((h, w), dtype=bool)
    for c in cells:
        covered |= c.pixels
    # The distant part as the lights residual has it, but with the true
    # radiance at the local pixels no mesh covers (exact at the centre).
    dome = radiance.copy()
    for s in recon.suns:
        if s.pixels is not None and s.fill is not None:   # None: read back from a stage
            dome[s.pixels] = s.fill
    # The fill needs only the covered pixels (the weld moves vertices, not
    # pixels), so it runs beside the weld, the meshes and the textures (its
    # solves and the compiled loops release the GIL; the fill is the longer).
    with ThreadPoolExecutor(max_workers=1) as pool:
        filled = (pool.submit(fill_dome, dome, covered, known=_distant_pixels(recon))
                  if covered.any() else None)
        # where layers meet, one vertex on the corner's ray for all (no crack)
        if weld is not None:
            cells, _ = weld_corners(cells, h, w, rule=weld)
        surfaces = []
        for name, c in zip(names, cells):
            m = cells_mesh(c, h, w)
            surfaces.append(EmissiveSurface(
                name=name, points=m.points, st=m.st, face_vertex_counts=m.face_vertex_counts,
                face_vertex_indices=m.face_vertex_indices, pixels=m.pixels,
                texture=layer_texture(radiance, m.pixels), lattice=lattice))
        if filled is not None:
            dome = filled.result()
    return EmissiveRepresentation(surfaces=surfaces, dome=dome, filled=covered)


def _distant_pixels(recon):
    """The pixels the fill reads: those of the distant layers, when any owns
    a pixel (the artist's word for what is far), else None (every pixel no
    surface covers). Unowned pixels between layers hold their surfaces'
    blurred edges."""
    distant = [k for k, lr in enumerate(recon.layers) if not lr.is_local]
    if not distant:
        return None
    known = np.isin(recon.owner, distant)
    return known if known.any() else None
