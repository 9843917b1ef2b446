"""Filling the sky behind local layers: the methods against a known background.

Usage::

    .venv/bin/python benchmarks/bench_fill.py [--height 256] [--runs 3] [--speed 800 2048]

Truths:

* ``canyon``: :func:`envydepth_usd.synthetic.street_canyon` extracted with
  its annotation; the hole is the emissive representation's (the ground
  and both facades' meshes); the truth is the same scene rendered without
  its facades (the sky and the sun behind them). Scored on the hole's
  pixels above the horizon that see the sky there (the ground's hole below
  the horizon has no distant truth).
* ``city``, ``sunrise``, ``sunset`` (Debian blender-data's CC0 probes): two
  facade-shaped holes (40 degrees wide, from the horizon to 45 degrees up,
  a quarter round from the sun) and the whole lower hemisphere; the truth
  is the probe's own pixels there, scored 20 degrees up and more (where
  these probes show sky; below, buildings and trees no fill can know).

Every method reads, as the emissive representation does, only the distant
layers' pixels (the canyon's ``sky``; the probes: everything outside the
hole) beyond a ``--margin`` of pixels around the hole. Scores: the
luminance-weighted mean relative error over the scored pixels (``sum |F -
T| / sum T`` on luminance), the 99th percentile of the luminance jump
between a hole pixel and its outside 4-neighbours over the truth's own jump
at the same pairs (1: as continuous as the true background), and the median
time of ``--runs`` runs (``biharmonic``: scikit-image's
``inpaint_biharmonic``, one run). ``--speed`` times each method on an
``H x 2H`` probe with a lower hemisphere and two facades as the hole.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from envydepth_usd import synthetic  # noqa: E402
from envydepth_usd.annotations import parse_annotations  # noqa: E402
from envydepth_usd.colour import luminance  # noqa: E402
from envydepth_usd.emissive.fill import DEFAULT_MARGIN, METHODS, fill_dome, grow  # noqa: E402
from envydepth_usd.emissive.representation import emissive_representation  # noqa: E402
from envydepth_usd.latlong import pixel_directions  # noqa: E402
from envydepth_usd.pipeline import extract  # noqa: E402
from envydepth_usd.probe import probe_from_array  # noqa: E402

WORLDS = Path("/usr/share/blender/datafiles/studiolights/world")


def canyon_extraction(h):
    """The street canyon's scene, its extraction at ``h`` rows and that
    extraction's emissive representation."""
    scene = synthetic.street_canyon()
    cp = synthetic.canyon_probe(h, scene)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = extract(parse_annotations(synthetic.canyon_annotation()),
                      probe=probe_from_array(cp.radiance))
    return scene, rec, emissive_representation(rec)


def canyon_case(h):
    scene, rec, rep = canyon_extraction(h)
    dome = rec.radiance.copy()
    for s in rec.suns:
        dome[s.pixels] = s.fill
    open_scene = dataclasses.replace(scene, wall_xz=np.zeros((0, 2)))
    truth, _, sid = open_scene.render(h, 2 * h, supersample=4)
    sun = np.zeros((h, 2 * h), bool)
    for s in rec.suns:
        sun |= s.pixels
    score = rep.filled & (sid == synthetic.SKY) & ~sun
    truth = truth.copy()
    truth[sun] = dome[sun]
    distant = [k for k, lr in enumerate(rec.layers) if not lr.is_local]
    known = np.isin(rec.owner, distant) & ~rep.filled
    return dome, rep.filled, truth, score, known


def facade_hole(h, w, centres_deg=(60.0, -120.0), width_deg=40.0, top_deg=45.0):
    d = pixel_directions(h, w)
    az = np.degrees(np.arctan2(d[..., 0], d[..., 2]))
    el = np.degrees(np.arcsin(np.clip(d[..., 1], -1, 1)))
    hole = el < 0
    for c in centres_deg:
        da = (az - c + 180.0) % 360.0 - 180.0
        hole |= (np.abs(da) < width_deg / 2) & (el < top_deg)
    return hole


def probe_case(name, h):
    from envydepth_usd.probe import read_probe
    from envydepth_usd.sun import detect_sources
    from scipy import ndimage

    p = WORLDS / f"{name}.exr"
    if not p.is_file():
        return None
    rad = np.asarray(read_probe(p).radiance, dtype=np.float64)
    f = h / rad.shape[0]
    if f != 1:
        rad = ndimage.zoom(rad, (f, f, 1), order=1)
    rad = np.maximum(rad, 0).astype(np.float32)
    suns = detect_sources(rad)
    dome = rad.copy()
    sun = np.zeros(rad.shape[:2], bool)
    for s in suns:
        dome[s.pixels] = s.fill
        sun |= s.pixels
    # facades away from the sun (opposite its azimuth, a quarter round)
    az0 = 0.0
    if suns:
        dsun = suns[0].direction
        az0 = float(np.degrees(np.arctan2(dsun[0], dsun[2])))
    hole = facade_hole(h, 2 * h, centres_deg=(az0 + 90.0, az0 - 110.0))
    el = np.degrees(np.arcsin(np.clip(pixel_directions(h, 2 * h)[..., 1], -1, 1)))
    # scored where these probes show sky: 20 degrees up and more
    return dome, hole, dome, hole & (el > 20) & ~sun, None


def border_pairs(hole):
    """(hole pixel, outside 4-neighbour) pairs: rows and columns of each."""
    h, w = hole.shape
    out = []
    for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        r, c = np.nonzero(hole)
        rr, cc = r + dr, (c + dc) % w
        ok = (rr >= 0) & (rr < h)
        r, c, rr, cc = r[ok], c[ok], rr[ok], cc[ok]
        edge = ~hole[rr, cc]
        out.append((r[edge], c[edge], rr[edge], cc[edge]))
    return [np.concatenate(x) for x in zip(*out)]


def scores(out, truth, hole, score):
    """Mean relative error on the scored pixels, and the 99th percentile of
    the jump across the hole's border over the truth's own jump there."""
    y_out, y_t = luminance(out), luminance(truth)
    err = np.abs(y_out - y_t)[score].sum() / max(y_t[score].sum(), 1e-300)
    r, c, rr, cc = border_pairs(hole)
    jump = np.abs(y_out[r, c] - y_out[rr, cc])
    true = np.abs(y_t[r, c] - y_t[rr, cc])
    return err, float(np.percentile(jump, 99) / max(np.percentile(true, 99), 1e-12))


def run_method(method, dome, hole, known, margin):
    """One fill as the emissive representation runs it; ``biharmonic``:
    scikit-image's, on the same pixels."""
    if method != "biharmonic":
        return fill_dome(dome, hole, method, margin=margin, known=known)
    from skimage.restoration import inpaint_biharmonic

    g = grow(hole, margin)
    if known is not None:
        g |= ~known
    out = inpaint_biharmonic(dome, g, channel_axis=-1)
    out[~hole] = dome[~hole]
    return np.maximum(out, 0.0)


def timed(fn, runs):
    ts, out = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return out, statistics.median(ts)


def picture(path, h):
    """The canyon's probe, the emissive dome before the fill (invented pixels
    black) and after, one above the other, tone-mapped alike."""
    from envydepth_usd.colour import tonemapped_preview
    from envydepth_usd.imagefile import write_png
    from envydepth_usd.latlong import pixel_solid_angles

    _, rec, rep = canyon_extraction(h)
    holed = rep.dome.copy()
    holed[rep.filled] = 0.0
    stack = np.concatenate([rec.radiance, holed, rep.dome], axis=0)
    # one exposure for the three: the probe's own key (the other panels
    # weigh nothing in the log average)
    dom = pixel_solid_angles(h, 2 * h)
    dom = np.concatenate([dom, 0 * dom, 0 * dom], axis=0)
    rgb8 = tonemapped_preview(np.minimum(stack, 50.0), solid_angle=dom)
    write_png(path, rgb8)
    print(f"wrote {path} ({2 * h}x{3 * h}); filled {rep.filled.mean():.0%} of the dome")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--height", type=int, default=256)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--speed", type=int, nargs="*", default=[])
    ap.add_argument("--margin", type=int, default=DEFAULT_MARGIN)
    ap.add_argument("--methods", nargs="*", default=list(METHODS) + ["biharmonic"])
    ap.add_argument("--cases", nargs="*", default=["canyon", "city", "sunrise", "sunset"])
    ap.add_argument("--picture", type=Path, default=None,
                    help="write the canyon's probe, its dome with the surfaces' pixels black, "
                         "and the filled dome, stacked, to this PNG (docs/emissive_fill.png)")
    args = ap.parse_args(argv)
    if args.picture:
        picture(args.picture, args.height)
        return
    print(f"| case ({2 * args.height}x{args.height}) | method | mean rel. error (lum.) "
          "| border jump / true jump (99th pct) | time |")
    print("| --- | --- | --- | --- | --- |")
    for case in args.cases:
        c = canyon_case(args.height) if case == "canyon" else probe_case(case, args.height)
        if c is None:
            print(f"| {case} | (probe missing) | | | |")
            continue
        dome, hole, truth, score, known = c
        for m in args.methods:
            def fn(m=m, dome=dome, hole=hole, known=known):
                return run_method(m, dome, hole, known, args.margin)
            out, t = timed(fn, args.runs if m != "biharmonic" else 1)
            e, jump = scores(np.asarray(out, dtype=np.float64), truth, hole, score)
            print(f"| {case} | {m} | {e:.1%} | {jump:.2f} | {t:.2f} s |", flush=True)
    for h in args.speed:
        w = 2 * h
        d = pixel_directions(h, w)
        dome = np.stack([1 + 0.5 * d[..., 1], 1 + 0.2 * d[..., 0], 0.7 + 0 * d[..., 2]],
                        -1).astype(np.float32)
        hole = facade_hole(h, w)
        for m in [x for x in args.methods if x != "biharmonic"]:
            _, t = timed(lambda m=m, dome=dome, hole=hole: fill_dome(dome, hole, m, margin=args.margin),
                         args.runs)
            print(f"| speed {w}x{h}, hole {hole.mean():.0%} | {m} | | | {t:.2f} s |", flush=True)


if __name__ == "__main__":
    main()
