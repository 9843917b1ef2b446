"""Regenerate the bundled samples in sample_stages/ (committed; run only to
change them). Not shipped: the samples are package data, this script is not.

    .venv/bin/python scripts/make_samples.py

* ``room/``: a synthetic box room (envydepth_usd.synthetic.box_room) rendered
  at 1024x512 with 2x2 supersampling, and its annotation document: window,
  lamp, floor, ceiling, walls (extruded from the floor).
* ``room/room_256.*``: the same room at 256x128 and its ready-made stage
  (``room_256.usdc`` + its residual and emissive textures) to open at once.
* ``courtyard/``: Poly Haven's CC0 "courtyard" HDRI as shipped by Debian's
  blender-data (licence in courtyard/LICENSE.txt), with a ground plane, a distant sky,
  the porch roof and the walls extruded from the ground.
* ``city/``: Poly Haven's CC0 "portland_landing_pad" HDRI (blender-data's
  ``city.exr``, licence in city/LICENSE.txt): a rooftop landing pad under a
  hazy sun, with the pad as a ground plane, the buildings extruded from it
  and a distant sky. No stroke comes near the sun: it becomes the stage's
  DistantLight by itself.
"""

import json
import shutil
from pathlib import Path

import numpy as np

from envydepth_usd.imagefile import write_exr
from envydepth_usd.synthetic import box_room, room_annotation

SAMPLES_DIR = Path(__file__).resolve().parents[1] / "sample_stages"


def line(v, u0=0.02, u1=0.98, n=9):
    return [[round(float(u), 4), v] for u in np.linspace(u0, u1, n)]


def room():
    r = box_room()
    rad, _, _ = r.render(512, 1024, supersample=2)
    write_exr(SAMPLES_DIR / "room" / "room.exr", rad)
    doc = room_annotation(r, probe="room.exr", window_distance=3.0)
    (SAMPLES_DIR / "room" / "room.json").write_text(json.dumps(doc, indent=2) + "\n")


def courtyard():
    src = Path("/usr/share/blender/datafiles/studiolights/world")
    shutil.copyfile(src / "courtyard.exr", SAMPLES_DIR / "courtyard" / "courtyard.exr")
    shutil.copyfile(src / "license.txt", SAMPLES_DIR / "courtyard" / "LICENSE.txt")
    doc = {
        "format": "envydepth-annotations", "version": 1,
        "probe": "courtyard.exr", "probe_colorspace": None,
        "layers": [
            {"name": "ground", "primitive": {"type": "horizontal_plane", "height": -1.6,
                                             "max_distance": 60.0},
             "strokes": [{"mode": "include", "radius_deg": 4.0, "points": line(0.85)},
                         {"mode": "include", "radius_deg": 2.0, "points": line(0.68)},
                         {"mode": "include", "radius_deg": 1.5, "points": line(0.6, 0.3, 0.46, 4)},
                         {"mode": "exclude", "radius_deg": 2.0, "points": line(0.45)}]},
            {"name": "sky", "primitive": {"type": "distant"},
             "strokes": [{"mode": "include", "radius_deg": 2.0, "points": line(0.3, 0.42, 0.62, 5)},
                         {"mode": "exclude", "radius_deg": 2.0, "points": line(0.08)},
                         {"mode": "exclude", "radius_deg": 2.0, "points": line(0.6, 0.3, 0.46, 4)}]},
            {"name": "roof", "primitive": {"type": "horizontal_plane", "height": 1.5},
             "strokes": [{"mode": "include", "radius_deg": 3.0, "points": line(0.08)},
                         {"mode": "exclude", "radius_deg": 2.0, "points": line(0.45)},
                         {"mode": "exclude", "radius_deg": 2.0, "points": line(0.3, 0.42, 0.62, 5)}]},
            {"name": "walls", "primitive": {"type": "extrusion", "reference": "ground"},
             "strokes": [{"mode": "include", "radius_deg": 2.0, "points": line(0.45, 0.02, 0.38, 5)},
                         {"mode": "include", "radius_deg": 2.0, "points": line(0.45, 0.62, 0.98, 5)},
                         {"mode": "include", "radius_deg": 1.5, "points": line(0.48, 0.42, 0.58, 4)},
                         {"mode": "exclude", "radius_deg": 3.0, "points": line(0.08)},
                         {"mode": "exclude", "radius_deg": 3.0, "points": line(0.85)}]},
        ],
    }
    (SAMPLES_DIR / "courtyard" / "courtyard.json").write_text(json.dumps(doc, indent=2) + "\n")


def segments(v, spans, n=4):
    """Points along row ``v`` over each ``(u0, u1)`` span, one stroke each."""
    return [line(v, u0, u1, n) for u0, u1 in spans]


#: Where the buildings stand along the horizon (u spans), read off the probe.
CITY_BUILDINGS = [(0.01, 0.11), (0.14, 0.21), (0.23, 0.26), (0.29, 0.37), (0.48, 0.60),
                  (0.63, 0.70), (0.77, 0.85), (0.88, 0.94)]


def city():
    src = Path("/usr/share/blender/datafiles/studiolights/world")
    (SAMPLES_DIR / "city").mkdir(exist_ok=True)
    shutil.copyfile(src / "city.exr", SAMPLES_DIR / "city" / "city.exr")
    shutil.copyfile(src / "license.txt", SAMPLES_DIR / "city" / "LICENSE.txt")

    def strokes(mode, radius, lines):
        return [{"mode": mode, "radius_deg": radius, "points": pts} for pts in lines]

    doc = {
        "format": "envydepth-annotations", "version": 1,
        "probe": "city.exr", "probe_colorspace": None,
        "layers": [
            # the pad and its markings, up to its edge (v = 0.55, about 18 m away)
            {"name": "ground", "primitive": {"type": "horizontal_plane", "height": -1.7,
                                             "max_distance": 60.0},
             "strokes": strokes("include", 4.0, [line(0.9), line(0.78)])
             + strokes("include", 2.0, [line(0.66)])
             + strokes("include", 1.0, [line(0.565)])
             + strokes("exclude", 1.5, segments(0.45, CITY_BUILDINGS))},
            # the facades, standing on the pad's far edge
            {"name": "buildings", "primitive": {"type": "extrusion", "reference": "ground",
                                                "max_distance": 80.0},
             "strokes": strokes("include", 2.0, segments(0.43, CITY_BUILDINGS))
             + strokes("include", 0.8, [line(0.515)])
             + strokes("exclude", 3.0, [line(0.1)])
             + strokes("exclude", 1.5, [line(0.6)])},
            {"name": "sky", "primitive": {"type": "distant"},
             "strokes": strokes("include", 4.0, [line(0.08)])
             + strokes("include", 2.0, [line(0.2, 0.02, 0.4, 5), line(0.2, 0.7, 0.98, 5)])
             + strokes("include", 1.0, [line(0.42, 0.39, 0.46, 3)])
             + strokes("exclude", 1.5, segments(0.45, CITY_BUILDINGS))},
        ],
    }
    (SAMPLES_DIR / "city" / "city.json").write_text(json.dumps(doc, indent=2) + "\n")


def room_preview_stage():
    """A ready-made stage to open at once (usdview, Blender): the room at
    256x128, so the file stays small (32k VPLs)."""
    from envydepth_usd.annotations import load_annotations
    from envydepth_usd.pipeline import extract
    from envydepth_usd import usd

    r = box_room()
    rad, _, _ = r.render(128, 256, supersample=2)
    write_exr(SAMPLES_DIR / "room" / "room_256.exr", rad)
    doc = room_annotation(r, probe="room_256.exr", window_distance=3.0)
    (SAMPLES_DIR / "room" / "room_256.json").write_text(json.dumps(doc, indent=2) + "\n")
    rec = extract(load_annotations(SAMPLES_DIR / "room" / "room_256.json"))
    usd.write_stage(rec, SAMPLES_DIR / "room" / "room_256.usdc")


if __name__ == "__main__":
    room()
    courtyard()
    city()
    room_preview_stage()
