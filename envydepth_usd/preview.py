"""``envydepth preview``: test objects under plain IBL and under a stage's
local lighting, side by side (the paper's figures 4-6 in miniature).

The original probe is rebuilt from the stage itself, exactly: the residual
plus every VPL's radiance at its pixel (the pixels a layer claimed are zero
in the residual). Panel (a) lights the test scene with that probe as a
dome; panel (b) with the local lights (the VPLs reduced to a light budget
with :func:`~envydepth_usd.lights.reduce_vpls`, or an authored
``lightRepresentation`` variant read back from the stage) plus the residual
dome. Both show the probe as background; the ground shadow catcher sits on
the highest floor plane of the annotation (a ``horizontal_plane`` with a
negative height), if any. Both panels are tone mapped together (Reinhard,
one exposure) so they compare.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .colour import display_encode, reinhard_tonemap
from .defaults import PREVIEW_LIGHTS
from .errors import InputError
from .lights import LightSet, allocate_budget, reduce_vpls
from .render import Lighting, default_camera, default_scene, render

__all__ = ["PREVIEW_LIGHTS", "PreviewInput", "original_probe", "floor_height",
           "render_panels", "compare_picture", "preview_stage"]

#: Dome samples: the probe (IBL panel) and the residual (local panel).
IBL_SAMPLES = 1024
RESIDUAL_SAMPLES = 256


@dataclass
class PreviewInput:
    probe: np.ndarray          # (H, W, 3) the original probe
    residual: np.ndarray       # (H, W, 3) the distant residual
    lights: LightSet           # the local lights
    ground: float | None       # floor height, or None
    label: str                 # what the local lights are


def original_probe(residual, vpl_sets) -> np.ndarray:
    """The probe: the residual plus each VPL's radiance at its pixel."""
    probe = np.array(residual, dtype=np.float64)
    for v in vpl_sets:
        if len(v):
            probe[v.pixels[:, 0], v.pixels[:, 1]] += v.radiance
    return probe


def floor_height(annotations) -> float | None:
    """The highest negative ``horizontal_plane`` height (the floor under the
    probe), or None."""
    hs = [lay.primitive.params.get("height") for lay in annotations.layers
          if lay.primitive.type == "horizontal_plane"]
    hs = [h for h in hs if h is not None and h < 0]
    return max(hs) if hs else None


def render_panels(inp: PreviewInput, width: int = 320, height: int = 200):
    """(ibl, local) linear renders of the default test scene."""
    scene = default_scene(inp.ground)
    cam = default_camera(scene)
    ibl = render(scene, Lighting(dome=inp.probe, samples=IBL_SAMPLES), cam, inp.probe,
                 width, height)
    local = render(scene, Lighting(dome=inp.residual, samples=RESIDUAL_SAMPLES,
                                   lights=inp.lights), cam, inp.probe, width, height)
    return ibl, local


def compare_picture(panels, labels, gap: int = 4, band: int = 22) -> np.ndarray:
    """Linear panels side by side, tone mapped together, labelled: uint8."""
    from .imagefile import draw_text
    h, w = panels[0].shape[:2]
    strip = np.concatenate([np.pad(p, ((0, 0), (0, gap if i < len(panels) - 1 else 0), (0, 0)))
                            for i, p in enumerate(panels)], axis=1)
    ldr = display_encode(np.clip(reinhard_tonemap(strip, key=0.18), 0, 1))
    out = np.zeros((h + band, ldr.shape[1], 3), dtype=np.uint8)
    out[band:] = ldr
    for i, text in enumerate(labels):
        out = draw_text(out, text, i * (w + gap) + 6, band - 6, 14)
    return out


def preview_stage(stage, output, *, variant: str | None = None, lights: int = PREVIEW_LIGHTS,
                  width: int = 320, height: int = 200) -> Path:
    """Render the comparison for a stage and write it as a PNG (atomically).

    Parameters
    ----------
    stage : path
        An EnvyDepth output stage.
    output : path
        The PNG to write.
    variant : {"disks", "spheres", "instanced"}, optional
        Render that authored light variant; default: the VPLs reduced to
        ``lights`` cluster lights.
    """
    from . import usd
    from .atomic import check_output_dir
    from .imagefile import read_image, write_png

    output = Path(output)
    if output.suffix.lower() != ".png":
        raise InputError(f"the preview is a PNG, found {output.suffix or 'no extension'!r}",
                         str(output))
    check_output_dir(output)
    c = usd.read_stage(stage)
    sets = [v for v in c.layers.values() if len(v)]
    if not sets:
        raise InputError("the stage has no local layer with VPLs: nothing local to "
                         "compare with plain IBL", str(stage))
    if not c.residual_path.is_file():
        raise InputError("the stage's distant residual is missing", str(c.residual_path))
    residual, _ = read_image(c.residual_path)
    if variant is None:
        shares = allocate_budget(sets, lights)
        local = LightSet.concatenate([reduce_vpls(v, b) for v, b in zip(sets, shares)])
        label = f"local: {len(local)} cluster lights + residual"
    else:
        local = LightSet.concatenate(list(usd.read_stage_lights(stage, variant).values()))
        label = f"local: {variant} ({len(local)}) + residual"
    inp = PreviewInput(original_probe(residual, sets), np.asarray(residual, np.float64),
                       local, floor_height(c.annotations), label)
    ibl, loc = render_panels(inp, width, height)
    write_png(output, compare_picture([ibl, loc], ["plain IBL (original probe)", label]))
    return output
