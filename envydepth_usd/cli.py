"""The ``envydepth`` command line.

::

    envydepth extract ANNOTATIONS.json -o STAGE.usda|.usdc [--selection fine|fast|exact] [--profile]
                      [--representation lights|emissive]
    envydepth propose PROBE --camera-height H [--scene interior|exterior] [-o ANNOTATIONS.json]
    envydepth demo [-o FOLDER] [--sample room|courtyard|city] [--no-preview] [--propose]
                   [--representation R]
    envydepth info STAGE [--representation lights|emissive]
    envydepth gui [PROBE|ANNOTATIONS|STAGE] [--quit-when-ready]
    envydepth usdview [STAGE] [-- USDVIEW_ARGS] | --print-env
    envydepth export-vpls STAGE -o VPLS.txt [--layer NAME] [--lights N]
    envydepth preview STAGE -o COMPARE.png [--variant V]

Exit status: 0 success, 2 bad input (the message names the file, field or
value), 1 internal error. Progress goes to stderr; the one-line summary to
stdout.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
import traceback
import warnings
from pathlib import Path

from . import __version__
from .errors import EnvyDepthWarning, InputError
from .resources import SAMPLE_NAMES, sample_annotations

__all__ = ["main"]


def summary_line(recon, seconds: float) -> str:
    """One line: pixels per layer, VPL count, total power, time
    (:func:`envydepth_usd.export.summary_line`)."""
    from .export import summary_line as line
    return line(recon, seconds)


def _run_extract(annotations_path, output, engine, progress, work_height=None, lights=None,
                 representation=None):
    """Check the output, load the document, extract, write (:mod:`.export`)."""
    from .timing import step
    with step("imports"):           # pxr, and below the engine (numba): counted apart
        from . import usd  # noqa: F401
        from .annotations import load_annotations
        from .export import check_output_paths, export_stage

    # Checks of the output alone first, so a typo costs no loading.
    check_output_paths(output, lights=lights)
    with step("imports"):
        from . import pipeline  # noqa: F401
    ann = load_annotations(annotations_path)
    return export_stage(ann, output, engine=engine, progress=progress,
                        work_height=work_height, lights=lights, representation=representation)


def _profiled(args):
    """A :func:`.timing.collect` when ``--profile`` was given, else a no-op."""
    import contextlib
    from .timing import collect
    return collect() if getattr(args, "profile", False) else contextlib.nullcontext()


def _print_profile(prof, recon, seconds) -> None:
    if prof is not None:
        from .timing import profile_table
        sys.stderr.write(profile_table(prof, recon.timings, seconds))


def cmd_extract(args, progress) -> int:
    t0 = time.perf_counter()
    with _profiled(args) as prof:
        result = _run_extract(args.annotations, args.output, args.selection, progress,
                              work_height=args.work_height, lights=args.lights,
                              representation=args.representation)
    print(summary_line(result.recon, time.perf_counter() - t0))
    _print_profile(prof, result.recon, time.perf_counter() - t0)
    return 0


def write_pictures(recon, folder: Path, stem: str) -> list[Path]:
    """The demo's PNGs: selections over the probe, false-colour distances."""
    from .imagefile import write_png
    from .pictures import distance_map, reconstruction_distance, selection_overlay
    import numpy as np

    local = np.zeros(recon.owner.shape, dtype=bool)
    for lr in recon.layers:
        local |= lr.local
    paths = [folder / f"{stem}_selections.png", folder / f"{stem}_distance.png"]
    write_png(paths[0], selection_overlay(recon.radiance, recon.owner, local))
    write_png(paths[1], distance_map(reconstruction_distance(recon)))
    return paths


def write_preview(stage: Path, folder: Path, stem: str, progress) -> Path:
    """The demo's contact sheet: IBL vs local lighting (preview.py)."""
    from .preview import preview_stage
    progress("preview", 0.0, "rendering the IBL / lights / emissive comparison")
    out = preview_stage(stage, folder / f"{stem}_preview.png")
    progress("preview", 1.0, "")
    return out


def cmd_demo(args, progress) -> int:
    sample = sample_annotations(args.sample)
    if not sample.is_file():
        raise InputError("bundled sample is missing; reinstall envydepth-usd", str(sample))
    folder = Path(args.output)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:  # a file in the way, no permission: bad input, not a bug
        raise InputError(f"cannot create the output folder ({e.strerror or e})", str(folder)) from None
    t0 = time.perf_counter()
    stem = args.sample
    if args.propose:                            # the proposal instead of the hand annotation
        import warnings as _w
        from .propose.files import propose_sample
        stem = f"{args.sample}_proposal"
        with _w.catch_warnings():
            _w.simplefilter("ignore", EnvyDepthWarning)     # the ceiling's estimate: in the document
            sample, _ = propose_sample(sample, folder, stem)
    stage = folder / f"{stem}.usdc"             # crate: a full-resolution VPL set is ~100 MB as text
    with _profiled(args) as prof:
        from .timing import step
        result = _run_extract(sample, stage, args.selection, progress,
                              representation=args.representation)
        with step("pictures"):
            pics = write_pictures(result.recon, folder, stem)
        if args.preview:
            with step("preview"):
                pics.append(write_preview(stage, folder, stem, progress))
    print(summary_line(result.recon, time.perf_counter() - t0))
    _print_profile(prof, result.recon, time.perf_counter() - t0)
    emissive = f" (and the {len(result.textures)} textures of the emissive representation)" \
        if result.textures else ""
    print(f"wrote {stage}, {result.residual.name}, "
          + ", ".join(p.name for p in pics) + f"{emissive} in {folder}")
    return 0


def cmd_propose(args, progress) -> int:
    """``envydepth propose PROBE --camera-height H``: a whole annotation
    document proposed from the probe (:mod:`.propose`)."""
    from .propose.files import default_output, propose_file, summary
    t0 = time.perf_counter()
    out = Path(args.output) if args.output else default_output(args.probe)
    progress("propose", 0.0, "proposing a layout")
    prop = propose_file(args.probe, out, args.camera_height, scene=args.scene)
    progress("propose", 1.0, "")
    print(summary(prop, out, time.perf_counter() - t0))
    return 0


def _add_propose_parser(sub):
    r = sub.add_parser("propose", help="propose a whole annotation document from the probe and "
                                       "the camera height")
    r.add_argument("probe", help="HDR lat-long probe")
    r.add_argument("--camera-height", type=float, required=True, metavar="H",
                   help="the probe's height above the floor or ground, metres")
    r.add_argument("--scene", choices=("interior", "exterior"), default=None,
                   help="force the kind of scene (default: decided from the probe: exterior "
                        "when bluish sky more than 30 degrees up covers at least 1%% of the sphere)")
    r.add_argument("-o", "--output", default=None,
                   help="annotation document to write (default: ./<probe>_proposal.json)")
    r.set_defaults(func=cmd_propose)
    return r


def cmd_info(args, progress) -> int:
    from . import usd
    if args.representation is not None:
        from .usd.emissive import select_representation
        before = select_representation(args.stage, args.representation)
        if before != args.representation:
            print(f"selected the {args.representation} representation (was {before or 'none'})")
    print(usd.describe_stage(args.stage))
    return 0


def _add_representation_option(parser, what: str) -> None:
    parser.add_argument("--representation", choices=("lights", "emissive"), default=None,
                        help=what)


# ---------------------------------------------------------------- GUI, usdview

#: Seconds ``envydepth gui --quit-when-ready`` waits for the first preview.
GUI_READY_TIMEOUT = 300.0

def cmd_gui(args, progress) -> int:
    """``envydepth gui [PATH]``: the annotation panel as a window."""
    path = Path(args.path) if args.path else None
    if path is not None and not path.exists():
        raise InputError("file not found; give a probe image, an annotation document (.json) "
                         "or an output stage (.usda/.usdc)", str(path))
    try:
        from .ui.app import run
    except ImportError as e:
        raise InputError(f"the GUI needs PySide6 ({e}); install it with "
                         "`pip install PySide6` (or run `make setup`)", "envydepth gui") from None
    if args.quit_when_ready:
        return run(path, quit_when_ready=GUI_READY_TIMEOUT)
    return run(path)


def cmd_usdview(args, progress) -> int:
    """``envydepth usdview [STAGE]``: usdview with the EnvyDepth plugin."""
    from usdview_plugin.launch import launch_usdview, shell_exports
    if args.print_env:
        print(shell_exports())
        return 0
    return launch_usdview(args.stage, extra=args.usdview_args)


def _add_ui_commands(sub) -> None:
    g = sub.add_parser("gui", help="paint strokes on a probe in the annotation panel")
    g.add_argument("path", nargs="?", help="probe image, annotation document (.json) or output "
                                           "stage (.usda/.usdc) to continue from")
    g.add_argument("--quit-when-ready", action="store_true",
                   help="do not wait for the user: quit once the window shows the file's first "
                        "propagation and 3D preview, printing what it shows (exit status 0), "
                        "or on an error or after "
                        f"{GUI_READY_TIMEOUT:g} s (1); checks that the GUI works here, also "
                        "with QT_QPA_PLATFORM=offscreen")
    g.set_defaults(func=cmd_gui)
    u = sub.add_parser("usdview", help="start usdview with the EnvyDepth plugin")
    u.add_argument("--print-env", action="store_true",
                   help="print the environment a usdview started by hand needs for the plugin "
                        "and the schema, as sh export lines (eval \"$(envydepth usdview "
                        "--print-env)\"), and exit")
    u.add_argument("stage", nargs="?", help="stage to open")
    u.add_argument("usdview_args", nargs=argparse.REMAINDER,
                   help="further arguments for usdview (after --)")
    u.set_defaults(func=cmd_usdview)
    for sp in (g, u):           # -q also after the subcommand, as for the others
        sp.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="no progress on stderr")


def _integer(lo: int, hi: int | None = None):
    """An argparse ``type``: an integer from ``lo`` (to ``hi``), else a
    message with the accepted range."""
    accepted = "a positive integer" if (lo, hi) == (1, None) else f"an integer from {lo} to {hi}"

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            n = lo - 1
        if n < lo or (hi is not None and n > hi):
            raise argparse.ArgumentTypeError(f"must be {accepted}, found {text!r}")
        return n
    return parse


_light_budget = _integer(1)
_work_height = _integer(16, 65536)
_pixels = _integer(16, 4096)


def _add_lights_option(parser) -> None:
    from .defaults import DEFAULT_BUDGET
    parser.add_argument("--lights", type=_light_budget, default=None, metavar="N",
                        help=("renderer-facing light budget of the whole stage "
                              f"(default: {DEFAULT_BUDGET})"))


def cmd_export_vpls(args, progress) -> int:
    """``envydepth export-vpls STAGE -o vpls.txt``: the original EnvyDepth VPL
    text format (``vplfile.py``), all VPLs or a light budget's clusters."""
    from . import usd
    from .atomic import check_output_dir
    from .lights import LightSet, allocate_budget, reduce_vpls
    from .vplfile import write_vpls
    import numpy as np

    out = Path(args.output)
    _check_not_input(out, args.stage)
    check_output_dir(out)
    contents = usd.read_stage(args.stage)
    _check_not_input(out, contents.residual_path, "the stage's residual")
    for texture in (contents.filled_path, *contents.emissive_textures.values()):
        if texture is not None:
            _check_not_input(out, texture, "a texture of the stage")
    layers = contents.layers
    if args.layer:
        missing = [n for n in args.layer if n not in layers]
        if missing:
            raise InputError(f"no local layer named {missing[0]!r}; the stage has "
                             f"{', '.join(map(repr, layers)) or 'none'}", str(args.stage))
        layers = {n: layers[n] for n in args.layer}
    sets = [v for v in layers.values() if len(v)]
    if not sets:
        raise InputError("the stage has no VPLs to export (no local layer with VPLs)",
                         str(args.stage))
    if args.lights is None:
        pos = np.concatenate([v.positions for v in sets])
        nrm = np.concatenate([v.normals for v in sets])
        inten = np.concatenate([v.intensity for v in sets])
    else:
        shares = allocate_budget(sets, args.lights)
        red = LightSet.concatenate([reduce_vpls(v, b) for v, b in zip(sets, shares)])
        pos, nrm, inten = red.positions, red.axes, red.intensity
    write_vpls(out, pos, nrm, inten)
    print(f"wrote {len(pos)} VPLs from {len(sets)} layers to {out}")
    if contents.suns:
        import sys
        from .latlong import angles_of_direction
        for s in contents.suns:
            az, el = angles_of_direction(s.direction)
            print(f"note: the stage's distant source (azimuth {az:.2f} deg, elevation {el:.2f} "
                  f"deg, irradiance {', '.join(f'{e:.4g}' for e in s.irradiance)}) is not in "
                  f"{out.name}: the VPL format has no distant light (nor the dome); its energy "
                  "is in the stage's DistantLight /EnvyDepth/Sun*", file=sys.stderr)
    return 0


def _check_not_input(output: Path, source, what: str = "the input stage") -> None:
    """Refuse an output path that is one of the command's inputs."""
    from .export import same_file
    if Path(source).exists() and same_file(Path(output), Path(source)):
        raise InputError(f"the output is {what}; writing it would destroy it; choose "
                         "another output path", str(output))


def cmd_preview(args, progress) -> int:
    """``envydepth preview STAGE -o compare.png``: test objects under plain
    IBL and under the stage's local lighting, side by side (preview.py)."""
    from .preview import preview_stage
    _check_not_input(Path(args.output), args.stage)
    t0 = time.perf_counter()
    out = preview_stage(args.stage, args.output, variant=args.variant, lights=args.lights,
                        width=args.width, height=args.height)
    print(f"wrote {out} ({time.perf_counter() - t0:.1f} s)")
    return 0


def _add_preview_parser(sub):
    from .defaults import PREVIEW_LIGHTS
    v = sub.add_parser("preview", help="test objects under plain IBL, the stage's lights and "
                                         "its emissive representation")
    v.add_argument("stage")
    v.add_argument("-o", "--output", required=True, help="PNG to write")
    v.add_argument("--variant", choices=("disks", "spheres", "instanced"), default=None,
                   help="render this authored light variant (default: the VPLs reduced "
                        "to --lights cluster lights)")
    v.add_argument("--lights", type=_light_budget, default=PREVIEW_LIGHTS, metavar="N",
                   help=f"cluster lights when no --variant is given (default {PREVIEW_LIGHTS})")
    v.add_argument("--width", type=_pixels, default=320, help="panel width (default 320)")
    v.add_argument("--height", type=_pixels, default=200, help="panel height (default 200)")
    v.set_defaults(func=cmd_preview)
    return v


def _add_profile_option(parser) -> None:
    parser.add_argument("--profile", action="store_true",
                        help="print on stderr where the time went, step by step (imports, "
                             "probe read, selection, primitives, light reduction, authoring, "
                             "writes)")


def build_parser() -> argparse.ArgumentParser:
    from .defaults import DEFAULT_ENGINE, ENGINES

    p = argparse.ArgumentParser(prog="envydepth", description=(
        "Local lighting from one HDR lat-long probe (EnvyDepth): strokes -> selections -> "
        "primitives -> VPLs -> USD stage."))
    p.add_argument("--version", action="version", version=f"envydepth {__version__}")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("extract", help="annotation document -> USD stage")
    e.add_argument("annotations", help="annotation document (JSON, format 1)")
    e.add_argument("-o", "--output", required=True, help="stage to write (.usda or .usdc)")
    e.add_argument("--selection", choices=ENGINES, default=DEFAULT_ENGINE,
                   help=f"selection engine (default: {DEFAULT_ENGINE}; fine: the closest to the "
                        "paper's filter at edges; fast: about half fine's time; exact is for "
                        "small probes)")
    _add_lights_option(e)
    _add_representation_option(e, "the representation the stage selects (both are written; "
                                   "default: lights): cluster lights, or emissive proxies "
                                   "textured with the probe and a filled dome")
    e.add_argument("--work-height", type=_work_height, default=None, metavar="ROWS",
                   help="rows of the selection's work grid (default: from sigma_s); fewer "
                        "rows need less memory and time, at coarser selection edges")
    _add_profile_option(e)
    e.set_defaults(func=cmd_extract)

    d = sub.add_parser("demo", help="run the bundled sample and write pictures")
    d.add_argument("-o", "--output", default="envydepth-demo",
                   help="output folder (default: ./envydepth-demo)")
    d.add_argument("--sample", choices=SAMPLE_NAMES, default="room")
    d.add_argument("--selection", choices=ENGINES, default=DEFAULT_ENGINE)
    d.add_argument("--no-preview", dest="preview", action="store_false",
                   help="skip the IBL / local lighting contact sheet (<sample>_preview.png), "
                        "the slowest step")
    _add_representation_option(d, "the representation the stage selects (default: lights)")
    d.add_argument("--propose", action="store_true",
                   help="run the sample from its proposal (envydepth propose, with the camera "
                        "height of its hand annotation) instead of its hand annotation; writes "
                        "<sample>_proposal.json and <sample>_proposal.* beside")
    _add_profile_option(d)
    d.set_defaults(func=cmd_demo)

    i = sub.add_parser("info", help="what a stage holds")
    i.add_argument("stage")
    _add_representation_option(i, "first select this representation in the stage (rewrites "
                                   "the stage file, nothing else)")
    i.set_defaults(func=cmd_info)
    x = sub.add_parser("export-vpls", help="stage -> original EnvyDepth VPL text file")
    x.add_argument("stage")
    x.add_argument("-o", "--output", required=True, help="VPL text file to write")
    x.add_argument("--layer", action="append", metavar="NAME",
                   help="only this layer (repeatable; default: every local layer)")
    x.add_argument("--lights", type=_light_budget, default=None, metavar="N",
                   help="export N cluster lights instead of every VPL")
    x.set_defaults(func=cmd_export_vpls)
    v = _add_preview_parser(sub)
    r = _add_propose_parser(sub)
    _add_ui_commands(sub)
    for sp in (e, d, i, x, v, r):  # -q also after the subcommand
        sp.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="no progress on stderr")
    return p


class _Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl+C: the atomic writers clean up on the way out."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def main(argv=None) -> int:
    from .progress import StderrProgress

    parser = build_parser()
    args = parser.parse_args(argv)
    progress = StderrProgress(quiet=args.quiet)

    def show_warning(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(f"warning: {message}\n")

    old_term = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", EnvyDepthWarning)
            # numpy's overflow / invalid-value warnings name no file or field;
            # what they could mean is checked (finite probe, finite stage).
            warnings.simplefilter("ignore", RuntimeWarning)
            warnings.showwarning = show_warning
            return args.func(args, progress)
    except InputError as e:
        sys.stderr.write(f"error: {e}\n")
        return 2
    except KeyboardInterrupt as e:
        if getattr(e, "stage_written", False):
            sys.stderr.write("interrupted after the stage was written in full\n")
        else:
            sys.stderr.write("interrupted; nothing was overwritten\n")
        return 130
    except BrokenPipeError:
        # stdout closed early (``envydepth info s.usda | head``): not an error
        # of ours; keep Python from complaining again at exit.
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except MemoryError:
        sys.stderr.write("error: out of memory; use a smaller probe or --work-height "
                         "(a coarser selection grid)\n")
        return 2
    except RecursionError:
        sys.stderr.write("error: the input is nested too deeply\n")
        return 2
    except Exception as e:  # a bug: say so, keep the traceback for the report
        traceback.print_exc()
        sys.stderr.write(f"internal error: {type(e).__name__}: {e} "
                         "(please report it with the traceback above)\n")
        return 1
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
