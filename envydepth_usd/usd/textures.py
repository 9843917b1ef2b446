"""The stage's textures: named by their content, computed and written on a
second thread while the stage is built.

A stage has beside it the distant residual and, for the ``emissive``
representation, the filled dome and one radiance texture per layer
(:mod:`.residual`, :mod:`.emissive`). Computing the emissive representation
(numpy and scipy on probe-sized arrays) and writing the EXRs (OpenImageIO's
compression) mostly run outside Python's global interpreter lock, while
building the stage (the light-budget reduction, the USD authoring) mostly
holds it. So :class:`TextureWrite` does the first on a second thread while
the caller does the second, and the two overlap on a machine with two cores
or more. The stage needs only the textures' *names* (hashes of their
pixels), which :meth:`TextureWrite.files` hands over as soon as they are
computed, before any texture is written.

Nothing about the files changes: each texture is written atomically under
its final name (skipped when a file of that name and content is already
there), and the caller commits the stage only after :meth:`TextureWrite.wait`
returned. What a failed or interrupted write created is removed by
:meth:`TextureWrite.close` (the old stage never refers to it: a new
texture's name is new).
"""

from __future__ import annotations

import contextvars
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..imagefile import write_exr
from ..timing import step
from .emissive import EmissiveFiles, Texture, plan_emissive
from .residual import residual_digest, residual_path_for, same_residual

__all__ = ["TextureWrite", "plan_residual", "plan_textures", "write_texture"]


def plan_residual(recon, path) -> Texture:
    """The residual texture of ``recon`` beside the stage ``path``, named by
    its content (nothing is written)."""
    path = Path(path).absolute()
    pixels = np.ascontiguousarray(recon.residual, dtype=np.float32)
    if pixels.ndim != 3 or pixels.shape[2] != 3:
        raise InputError(f"the residual must be an (H, W, 3) image, found shape {pixels.shape}")
    return Texture(residual_path_for(path, residual_digest(pixels, recon.colorspace or None)),
                   pixels)


def plan_emissive_of(recon, path, emissive=None, lattice: int | None = None) -> EmissiveFiles:
    """The emissive representation's textures beside ``path``, named by
    their content: of ``emissive``, or of the representation computed from
    ``recon`` at ``lattice`` (nothing is written)."""
    if emissive is None:
        from ..emissive import emissive_representation
        emissive = emissive_representation(recon, lattice=lattice)
    shape = np.asarray(recon.residual).shape[:2]
    return plan_emissive(Path(path).absolute(), emissive, shape, recon.colorspace or None)


def plan_textures(recon, path, emissive=None,
                  lattice: int | None = None) -> tuple[Texture, EmissiveFiles]:
    """The textures a stage of ``recon`` at ``path`` is written with, named by
    their content (nothing is written): the residual, and the emissive
    representation (``emissive``, or computed from ``recon`` at ``lattice``)
    with its filled dome and layer radiances."""
    residual = plan_residual(recon, path)
    return residual, plan_emissive_of(recon, path, emissive, lattice)


def write_texture(path: Path, pixels: np.ndarray, colorspace) -> None:
    """One texture, atomically (:func:`~envydepth_usd.imagefile.write_exr`)."""
    write_exr(path, pixels, colorspace=colorspace)


def _names_only(files: EmissiveFiles) -> EmissiveFiles:
    return EmissiveFiles(representation=files.representation,
                         dome=Texture(files.dome.path, None),
                         layers={k: Texture(t.path, None) for k, t in files.layers.items()})


def _drop_pixels(representation) -> None:
    representation.dome = None
    for surface in representation.surfaces:
        surface.texture = None


@dataclass
class _Plan:
    recon: object
    path: Path
    residual: Texture
    emissive: object
    lattice: int | None


class TextureWrite:
    """The textures of one stage write, computed and written on a second thread.

    Parameters
    ----------
    recon : Reconstruction
        What the stage is written from.
    path : Path
        The stage's absolute path (the textures go beside it).
    residual : Texture
        The residual (:func:`plan_residual`), named on the caller's thread.
    emissive : EmissiveRepresentation, optional
        The emissive representation; computed from ``recon`` when None.
    lattice : int, optional
        Its lattice when computed.
    beside : bool
        On a second thread (default). False: everything on the caller's
        thread, when :meth:`files` is first called (for a process held to
        one core, where a second thread only competes; and the benchmark's
        baseline).

    Notes
    -----
    The thread runs in a copy of the caller's context, so
    :func:`~envydepth_usd.timing.step` records its steps (apart, as steps
    *beside* the caller's). Always end it with :meth:`close` (in a
    ``finally``).
    """

    def __init__(self, recon, path: Path, residual: Texture, emissive=None,
                 lattice: int | None = None, beside: bool = True) -> None:
        self.created: list[Path] = []
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._planned: Future = Future()
        self._plan = _Plan(recon, Path(path), residual, emissive, lattice)
        self._pool = self._done = None
        if beside:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="envydepth-textures")
            self._done = self._pool.submit(contextvars.copy_context().run, self._run,
                                           self._plan)

    def _run(self, plan: _Plan) -> None:
        try:
            with step("emissive representation"):
                files = plan_emissive_of(plan.recon, plan.path, plan.emissive, plan.lattice)
        except BaseException as e:
            self._planned.set_exception(e)
            raise
        # The stage needs the names only. The pixels stay in ``todo`` alone
        # (a representation computed here is nobody else's: its arrays are
        # dropped too), so each texture's memory goes once it is written;
        # probe-sized, they are 100 MB each at 4096x2048.
        todo = [plan.residual, *files.textures()]
        if plan.emissive is None:
            _drop_pixels(files.representation)
        self._planned.set_result(_names_only(files))
        colorspace = plan.recon.colorspace or None
        for i, t in enumerate(todo):
            todo[i] = None
            if self._cancel.is_set():
                return
            if same_residual(t.path, t.pixels, colorspace):
                continue                # the old stage may be using it: kept as is
            # A new name: the old stage still refers to its own textures. (A
            # file of that name with other pixels is damaged, or a 1 in 4e9
            # hash collision: it is replaced, not removed on failure.)
            if not t.path.exists():
                with self._lock:
                    self.created.append(t.path)
            with step("residual write" if i == 0 else "texture write"):
                write_texture(t.path, t.pixels, colorspace)
            del t

    def files(self) -> EmissiveFiles:
        """The emissive representation and its textures' names (their pixels
        None), as soon as they are computed; re-raises the thread's error."""
        if self._done is None:              # not beside: all of it, here and now
            self._done = Future()
            try:
                self._run(self._plan)
            except BaseException as e:
                self._done.set_exception(e)
                raise
            self._done.set_result(None)
        return self._planned.result()

    def wait(self) -> None:
        """Until every texture is written; re-raises the thread's error."""
        if self._pool is None:
            self.files()
        self._done.result()

    def close(self, committed: bool) -> None:
        """Stop writing (after the texture in hand), wait for the thread, and,
        unless the stage was ``committed``, remove the textures it created."""
        self._cancel.set()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
        if not committed:
            with self._lock:
                created = list(self.created)
            for p in created:
                if p.exists():
                    p.unlink()              # no stage refers to it
