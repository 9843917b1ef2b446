"""The export that ``envydepth extract`` and the panel's *Export stage* both run.

:func:`export_stage` does, in order: every check that needs no computing
(the stage's extension, the light budget, the output folder exists and can
be written, the output is not a folder and would not overwrite or remove the
probe or the annotation document, the memory the run needs is available),
then the extraction (:func:`~envydepth_usd.pipeline.extract`), then the
atomic write of the stage and its residual
(:func:`~envydepth_usd.usd.author.write_stage_files`). No Qt here: the panel
calls it from its export thread.

Every failure the user can do something about is an
:class:`~envydepth_usd.errors.InputError`: an operating-system error while
writing (``cannot write FOLDER: no space left on device``) and running out of
memory included.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["ExportResult", "check_output_paths", "export_stage", "same_file", "summary_line"]


@dataclass
class ExportResult:
    """What :func:`export_stage` wrote and how long it took."""

    recon: object           # Reconstruction
    stage: Path
    residual: Path
    seconds: float
    textures: tuple = ()    # the emissive representation's EXRs


def _fmt_power(p):
    return "(" + ", ".join(f"{v:.4g}" for v in p) + ")"


def summary_line(recon, seconds: float) -> str:
    """One line: pixels per layer, VPL count, total power, the distant
    sources (the sun), time."""
    parts = []
    for lr in recon.layers:
        kind = "distant" if not lr.is_local else f"{len(lr.vpls)} VPLs"
        miss = f", {lr.missed} missed" if lr.missed else ""
        parts.append(f"{lr.name}: {int(lr.selection.sum())} px ({kind}{miss})")
    power = sum((lr.vpls.total_power() for lr in recon.layers if len(lr.vpls)),
                np.zeros(3))
    suns = ""
    if recon.suns:
        share = 100 * sum(s.power_share for s in recon.suns)
        suns = f" | {len(recon.suns)} distant source(s) as DistantLight ({share:.1f} % of the power)"
    return (f"{'; '.join(parts) or 'no layers'} | {recon.vpl_count()} VPLs, "
            f"total power {_fmt_power(power)}{suns} | {seconds:.2f} s")


def same_file(a: Path, b: Path) -> bool:
    """The same file: equal after resolving symlinks and ``..``, or the same
    inode (hard links)."""
    try:
        if a.resolve() == b.resolve():
            return True
    except (OSError, RuntimeError):
        pass
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_output_paths(output, annotations=None, lights=None) -> Path:
    """Every check of an export's output that needs no computing.

    Parameters
    ----------
    output : path
        The stage to write.
    annotations : Annotations, optional
        The document exported: its file (``source``) and its probe must be
        neither the stage nor of the stage's residual naming.
    lights : int, optional
        The light budget (checked when given).

    Returns
    -------
    Path
        ``output`` as a Path.

    Raises
    ------
    InputError
        Naming the path and what is wrong: a bad extension, a missing or
        unwritable folder, a folder in the way, or an input the output would
        overwrite or remove.
    """
    from . import usd
    from .atomic import check_writable

    output = Path(output)
    usd.author.stage_format(output)
    if lights is not None:
        usd.author.check_light_budget(lights)
    check_writable(output)
    if annotations is None:
        return output
    inputs = [("the probe", annotations.probe_path())]
    if annotations.source is not None:
        inputs.insert(0, ("the annotation document", Path(annotations.source)))
    for what, path in inputs:
        if same_file(output, path):
            raise InputError(f"the output stage is {what}; writing it would destroy "
                             f"{what}; choose another output path", str(output))
        if (usd.author.is_residual_name(output, path.name)
                and same_file(output.absolute().parent, path.absolute().parent)):
            raise InputError(f"{what} ({path}) has the name this tool gives the stage's "
                             f"textures ({output.stem}_residual|filled|emissive.<hash>.exr) "
                             "and could be overwritten or removed; rename it or choose "
                             "another output path", str(output))
    return output


def export_stage(annotations, output, *, probe=None, engine=None, progress=None,
                 work_height=None, lights=None, representation=None) -> ExportResult:
    """Check, extract and write one stage (see the module docstring).

    Parameters
    ----------
    annotations : Annotations
        A validated document.
    output : path
        The stage (``.usda``, ``.usdc`` or ``.usd``).
    probe : Probe, optional
        The probe, if already loaded (the panel's); else it is read.
    engine : str, optional
        Selection engine (default :data:`~envydepth_usd.selection.DEFAULT_ENGINE`).
    progress : callable, optional
        ``progress(stage, fraction, message)``; the write reports as ``"usd"``.
    work_height : int, optional
        The selection's work-grid height (see :mod:`.selection`).
    lights : int, optional
        The stage's light budget (default :data:`~envydepth_usd.lights.DEFAULT_BUDGET`).
    representation : str, optional
        The representation the stage selects, ``"lights"`` or ``"emissive"``
        (default :data:`~envydepth_usd.usd.author.DEFAULT_REPRESENTATION`;
        both are written).

    Returns
    -------
    ExportResult

    Raises
    ------
    InputError
        Bad input, an output that cannot be written, or not enough memory;
        the previous stage and residual are then untouched.
    """
    from . import usd
    from .atomic import os_error_message
    from .memory import check_memory, memory_message
    from .pipeline import extract
    from .selection import DEFAULT_ENGINE

    t0 = time.perf_counter()
    engine = DEFAULT_ENGINE if engine is None else engine
    budget = usd.author.DEFAULT_BUDGET if lights is None else lights
    representation = (usd.author.DEFAULT_REPRESENTATION if representation is None
                      else usd.author.check_representation(representation))
    output = check_output_paths(output, annotations, budget)
    check_memory(annotations, probe=probe, engine=engine, work_height=work_height)
    report = progress if progress is not None else (lambda s, f, m="": None)
    # Overflows are caught where they matter (finite checks of the probe and
    # of the stage); numpy's own warnings would only be noise here.
    try:
        with np.errstate(all="ignore"):
            recon = extract(annotations, probe=probe, engine=engine, progress=report,
                            work_height=work_height)
    except MemoryError:
        raise InputError(memory_message(annotations, probe=probe, engine=engine,
                                        work_height=work_height), str(output)) from None
    t1 = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            written = usd.author.write_stage_files(
                recon, output, progress=lambda f, m="": report("usd", f, m), lights=budget,
                representation=representation)
    except MemoryError:
        raise InputError(memory_message(annotations, probe=probe, engine=engine,
                                        work_height=work_height), str(output)) from None
    except OSError as e:
        folder = output.absolute().parent
        raise InputError(f"cannot write {folder}: {os_error_message(e)}", str(output)) from None
    recon.timings["usd"] = time.perf_counter() - t1
    return ExportResult(recon=recon, stage=written.stage, residual=written.residual,
                        seconds=time.perf_counter() - t0, textures=written.textures)
