"""``envydepth preview``: test objects under plain IBL and under a stage's
local lighting, side by side (the paper's figures 4-6 in miniature).

The original probe is rebuilt from the stage itself, exactly: the residual
plus every VPL's radiance at its pixel (the pixels a layer claimed are zero
in the residual). Panel (a) lights the test scene with that probe as a
dome; panel (b) with the local lights (the VPLs reduced to a light budget
with :func:`~envydepth_usd.lights.reduce_vpls`, or an authored
``lightRepresentation`` variant read back from the stage) plus the residual
dome; panel (c), when the stage holds the ``emissive`` representation,
with its textured proxies (lighting and occluding) and its filled dome
(:mod:`.proxy_light`). All show the probe as background; the ground shadow
catcher sits on the highest floor plane of the annotation (a
``horizontal_plane`` with a negative height), if any. The panels are tone mapped together (Reinhard,
one exposure) so they compare.

The stage's DistantLights (the sun, :attr:`StageContents.suns`) light every
panel as distant sources with sharp, parallel shadows
(:class:`~envydepth_usd.render.Lighting` ``suns``). In panel (a) that is
plain IBL with the sun's pixels integrated as the light they became (the
stage keeps only the sky's fill at those pixels): the same integral, without
the noise of sampling a few hundred very bright pixels. The background shows
the sun painted back (:func:`paint_suns`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .colour import display_encode, reinhard_tonemap
from .defaults import PREVIEW_LIGHTS
from .errors import InputError
from .lights import LightSet, allocate_budget, reduce_vpls
from .render import Lighting, default_camera, default_scene, render

__all__ = ["PREVIEW_LIGHTS", "PreviewInput", "original_probe", "paint_suns", "floor_height",
           "preview_input", "render_panels", "compare_picture", "preview_stage",
           "emissive_label"]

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
    suns: list = field(default_factory=list)   # DistantSource: the stage's DistantLights
    emissive: object = None    # EmissiveRepresentation: the third panel, if any


def original_probe(residual, vpl_sets) -> np.ndarray:
    """The probe: the residual plus each VPL's radiance at its pixel."""
    probe = np.array(residual, dtype=np.float64)
    for v in vpl_sets:
        if len(v):
            probe[v.pixels[:, 0], v.pixels[:, 1]] += v.radiance
    return probe


def paint_suns(probe, suns) -> np.ndarray:
    """The probe with each distant source painted back as a uniform disk.

    Each source's irradiance is spread over the pixels whose centres lie
    within its angular radius (at least the pixel nearest its direction),
    at the radiance that gives back that irradiance (``sum L dOmega``),
    over the fill the probe keeps there. For showing the probe (a
    background); the lighting uses the sources themselves.
    """
    from .latlong import pixel_directions, pixel_solid_angles
    out = np.array(probe, dtype=np.float64)
    if not len(suns):
        return out
    h, w = out.shape[:2]
    dirs = pixel_directions(h, w)
    dw = pixel_solid_angles(h, w)
    for sun in suns:
        cos = dirs @ np.asarray(sun.direction, dtype=np.float64)
        disk = cos >= np.cos(np.radians(sun.angle) / 2)
        if not disk.any():
            disk = cos == cos.max()
        out[disk] += np.asarray(sun.irradiance, dtype=np.float64) / dw[disk].sum()
    return out


def floor_height(annotations) -> float | None:
    """The highest negative ``horizontal_plane`` height (the floor under the
    probe), or None."""
    hs = [lay.primitive.params.get("height") for lay in annotations.layers
          if lay.primitive.type == "horizontal_plane"]
    hs = [h for h in hs if h is not None and h < 0]
    return max(hs) if hs else None


def render_panels(inp: PreviewInput, width: int = 320, height: int = 200):
    """(ibl, local) linear renders of the default test scene, and the
    emissive representation's third when ``inp.emissive`` holds one.

    Reflections see the same distant background in every panel, with the
    suns painted in: the probe (IBL), the residual (the lights: black where
    local layers took pixels, the lights themselves only as glossy
    highlights), the filled dome past the proxies (emissive).
    """
    scene = default_scene(inp.ground)
    cam = default_camera(scene)
    suns = tuple(inp.suns)
    background = paint_suns(inp.probe, suns)
    ibl = render(scene, Lighting(dome=inp.probe, samples=IBL_SAMPLES, suns=suns,
                                 environment=background), cam, background, width, height)
    local = render(scene, Lighting(dome=inp.residual, samples=RESIDUAL_SAMPLES,
                                   lights=inp.lights, suns=suns,
                                   environment=paint_suns(inp.residual, suns)),
                   cam, background, width, height)
    if inp.emissive is None:
        return ibl, local
    from .proxy_light import proxy_scene
    proxies = proxy_scene(inp.emissive)
    emissive = render(scene, Lighting(suns=suns, proxies=proxies,
                                      environment=paint_suns(proxies.dome, suns)),
                      cam, background, width, height)
    return ibl, local, emissive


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


def preview_input(stage, *, variant: str | None = None,
                  lights: int = PREVIEW_LIGHTS) -> PreviewInput:
    """What the comparison of a stage renders: its probe rebuilt, its
    residual, its local lights (``variant``, or the VPLs reduced to
    ``lights`` cluster lights), its floor and its DistantLights."""
    from . import usd
    from .imagefile import read_image

    c = usd.read_stage(stage, emissive=True)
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
    suns = list(c.suns)
    if suns:
        label += f" + {'sun' if len(suns) == 1 else f'{len(suns)} suns'}"
    return PreviewInput(original_probe(residual, sets), np.asarray(residual, np.float64),
                        local, floor_height(c.annotations), label, suns, c.emissive)


def emissive_label(inp: PreviewInput) -> str:
    """The third panel's label."""
    n = len(inp.emissive.surfaces)
    label = f"emissive: {n} {'proxy' if n == 1 else 'proxies'} + filled dome"
    if inp.suns:
        label += f" + {'sun' if len(inp.suns) == 1 else f'{len(inp.suns)} suns'}"
    return label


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
    from .atomic import check_output_dir
    from .imagefile import write_png

    output = Path(output)
    if output.suffix.lower() != ".png":
        raise InputError(f"the preview is a PNG, found {output.suffix or 'no extension'!r}",
                         str(output))
    check_output_dir(output)
    inp = preview_input(stage, variant=variant, lights=lights)
    panels = render_panels(inp, width, height)
    labels = ["plain IBL (original probe)", inp.label]
    if inp.emissive is not None:
        labels.append(emissive_label(inp))
    write_png(output, compare_picture(list(panels), labels))
    return output
