"""Would "other layers' include strokes count as excludes" be a better default?

    .venv/bin/python benchmarks/cross_layer_excludes.py [--width 512]

For each bundled sample (room, courtyard) and the interior annotation
(benchmarks/annotations/interior.json), the selections of ``extract``'s
engine (``fine``) on the probe box-averaged to ``--width``, as the document is
and with every layer given an exclude stroke over each include stroke of
the other layers; printed: the share of the sphere (solid angle) whose owner
changes, and each layer's owned and selected shares before -> after. Then
the first-time user's case on interior.exr: an include stroke on the floor,
then one on the ceiling (the panel's preview engine at 400x200): the
preview pixels each layer owns as painted, with the other layers' strokes as
excludes, and with the panel's *Stop 'floor' here* edit. Not a speed benchmark.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from envydepth_usd.annotations import SELECTION_DEFAULTS, Stroke, load_annotations
from envydepth_usd.latlong import pixel_solid_angles
from envydepth_usd.pipeline import compute_selections
from envydepth_usd.probe import read_probe
from envydepth_usd.resources import sample_annotations
from envydepth_usd.selection import partition
from envydepth_usd.ui.display import decimate
from envydepth_usd.ui.engine import PropagationEngine

ROOT = Path(__file__).resolve().parent


def others_exclude(layers):
    """Each layer's strokes plus an exclude copy of every other layer's include strokes."""
    return [tuple(strokes) + tuple(replace(s, mode="exclude") for j, o in enumerate(layers)
                                   if j != k for s in o if s.mode == "include")
            for k, strokes in enumerate(layers)]


def documents(width: int) -> None:
    for doc in (sample_annotations("room"), sample_annotations("courtyard"),
                ROOT / "annotations" / "interior.json"):
        ann = load_annotations(doc)
        rad = decimate(read_probe(ann.probe_path(), ann.probe_colorspace).radiance, width)
        omega = pixel_solid_angles(*rad.shape[:2])
        omega /= omega.sum()
        crossed = others_exclude([lay.strokes for lay in ann.layers])
        other = replace(ann, layers=tuple(replace(lay, strokes=s)
                                          for lay, s in zip(ann.layers, crossed)))
        (_, s0), (_, s1) = compute_selections(ann, rad), compute_selections(other, rad)
        o0, o1 = partition(s0), partition(s1)
        print(f"{Path(doc).name} at {rad.shape[1]}x{rad.shape[0]}: owner changes on "
              f"{omega[o0 != o1].sum():.1%} of the sphere")
        for k, lay in enumerate(ann.layers):
            print(f"  {lay.name:10s} owns {omega[o0 == k].sum():6.1%} -> {omega[o1 == k].sum():6.1%}"
                  f"   selects {omega[s0[k]].sum():6.1%} -> {omega[s1[k]].sum():6.1%}")
        print(f"  {'no layer':10s} owns {omega[o0 < 0].sum():6.1%} -> {omega[o1 < 0].sum():6.1%}")


def first_time_case() -> None:
    rad = read_probe("/usr/share/blender/datafiles/studiolights/world/interior.exr").radiance
    floor = (Stroke("include", 3.0, ((0.02, 0.9), (0.5, 0.9), (0.98, 0.9))),)
    ceiling = (Stroke("include", 3.0, ((0.02, 0.07), (0.5, 0.07), (0.98, 0.07))),)
    stopped = floor + tuple(replace(s, mode="exclude") for s in ceiling)
    for label, layers in (("as painted", [floor, ceiling]),
                          ("others exclude", others_exclude([floor, ceiling])),
                          ("the floor stopped at the ceiling (the panel's button)",
                           [stopped, ceiling])):
        eng = PropagationEngine(rad, dict(SELECTION_DEFAULTS), 400)
        res = eng.describe(eng.preview(layers), ["floor", "ceiling"])
        print(f"interior.exr, floor then ceiling, {label}: " + ", ".join(
            f"{n} owns {o.pixels} px" for n, o in zip(("floor", "ceiling"), res.ownership))
            + f" (of {res.owner.size})")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=512)
    a = ap.parse_args()
    documents(a.width)
    first_time_case()
