"""Blender/Cycles as an independent USD consumer: render an exported stage and
compare with the preview renderer (not part of the test run).

Set-up, once (bpy 5.0.1 needs Python 3.11 and its own venv: never mix its
bundled pxr with usd-core in one process)::

    python3 -m venv .venv-blender && .venv-blender/bin/pip install bpy==5.0.1

Run::

    .venv/bin/python benchmarks/validate_cycles.py [--variant disks spheres instanced]
                                                   [--samples 256] [--size 96]

It writes the bundled room (256 x 128) as a stage with 1024 lights, then for
each variant:

1. renders, with :mod:`envydepth_usd.render`, one diffuse sphere (albedo 0.8,
   radius 0.3 m) 0.9 m off the probe centre under that variant's lights (read
   back from the stage) plus the residual dome, no ground;
2. runs ``.venv-blender/bin/python`` on this file with ``--blender``: a fresh
   scene, a world (the importer needs one to turn the DomeLight into it),
   ``wm.usd_import`` of the stage with that variant selected, the imported
   proxy meshes and VPL point clouds deleted if any (they would block the
   dome; none are imported now that they are guides, which Blender skips),
   soft falloff off, the same sphere (Diffuse BSDF) and camera, Cycles on the
   CPU, no denoising, EXR out;
3. compares the two over the sphere's pixels (2 pixels in from its
   silhouette): the ratio of mean luminances and the RMS of per-pixel
   relative differences; for the SphereLight variants also against the
   preview with the lights' focus ignored (uniform in the front hemisphere),
   which is what Blender's importer makes of them (180-degree spot lights).

The ``as-is`` case is the stage as a user would import it: written with
its default variant (``disks``), imported with the importer's defaults and
nothing removed or changed (the guide-purpose ``Proxy`` and ``VPLs`` prims
must stay out by themselves), the sphere at the probe centre, compared with
the preview of the same sphere under the stage's lights and residual dome.
Its row also counts the meshes and point clouds Blender created (0 when the
stage imports right).

Blender is Z-up: a USD point (x, y, z) is Blender's (x, -z, y).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BLENDER_PY = REPO / ".venv-blender" / "bin" / "python"

SPHERE = {"centre": [0.9, -0.3, -0.5], "radius": 0.3, "albedo": 0.8}
CAMERA = {"eye": [0.0, 0.1, 1.6], "target": [0.9, -0.3, -0.5], "fov_deg": 30.0}
#: The "as-is" case: the sphere at the probe centre.
CENTRE_SPHERE = {"centre": [0.0, 0.0, 0.0], "radius": 0.3, "albedo": 0.8}
CENTRE_CAMERA = {"eye": [0.0, 0.1, 1.6], "target": [0.0, 0.0, 0.0], "fov_deg": 30.0}
CASES = ("disks", "spheres", "instanced", "as-is")


# --------------------------------------------------------------------------
# Blender side (runs in .venv-blender; imports only bpy and the stdlib)

def blender_main(job: dict) -> None:
    import math
    import bpy
    from mathutils import Vector

    def b(p):                       # USD Y-up -> Blender Z-up
        return Vector((p[0], -p[2], p[1]))

    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.world = bpy.data.worlds.new("World")
    bpy.ops.wm.usd_import(filepath=job["stage"])
    imported_geometry = sum(1 for o in bpy.data.objects
                            if o.type in ("MESH", "POINTCLOUD", "CURVES") and not o.modifiers)
    for o in list(bpy.data.objects) if not job.get("as_is") else ():
        if o.type == "LIGHT":
            if hasattr(o.data, "use_soft_falloff"):     # point and spot lights
                o.data.use_soft_falloff = False
            o.visible_camera = False
        elif o.type in ("MESH", "POINTCLOUD", "CURVES") and not o.modifiers:
            # proxies and VPL points; a PointInstancer is a point cloud
            # with a geometry-nodes modifier: keep it
            bpy.data.objects.remove(o, do_unlink=True)
    n_lights = sum(1 for o in bpy.data.objects if o.type == "LIGHT")
    # lights instanced by a PointInstancer live in a point cloud with
    # geometry nodes: count what the depsgraph makes of them
    dg = bpy.context.evaluated_depsgraph_get()
    n_inst = sum(1 for i in dg.object_instances if i.object.type == "LIGHT")

    s = job["sphere"]
    bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=s["radius"],
                                         location=b(s["centre"]))
    bpy.ops.object.shade_smooth()
    sphere = bpy.context.active_object
    mat = bpy.data.materials.new("diffuse")
    mat.use_nodes = True
    nt = mat.node_tree
    for nd in list(nt.nodes):
        nt.nodes.remove(nd)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    dif = nt.nodes.new("ShaderNodeBsdfDiffuse")
    dif.inputs["Color"].default_value = (s["albedo"],) * 3 + (1.0,)
    dif.inputs["Roughness"].default_value = 0.0
    nt.links.new(dif.outputs["BSDF"], out.inputs["Surface"])
    sphere.data.materials.append(mat)

    c = job["camera"]
    cam_data = bpy.data.cameras.new("cam")
    cam_data.angle = math.radians(c["fov_deg"])
    cam_data.sensor_fit = "HORIZONTAL"
    cam = bpy.data.objects.new("cam", cam_data)
    sc.collection.objects.link(cam)
    cam.location = b(c["eye"])
    direction = b(c["target"]) - b(c["eye"])
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    sc.camera = cam

    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = job["samples"]
    sc.cycles.use_denoising = False
    sc.cycles.max_bounces = 0          # direct light only, like the preview
    sc.cycles.light_sampling_threshold = 0.0   # no early termination of light samples
    sc.view_settings.view_transform = "Standard"
    sc.render.resolution_x = sc.render.resolution_y = job["size"]
    sc.render.resolution_percentage = 100
    sc.render.image_settings.file_format = "OPEN_EXR"
    sc.render.image_settings.color_depth = "32"
    sc.render.filepath = job["out"]
    t0 = time.time()
    bpy.ops.render.render(write_still=True)
    print(json.dumps({"lights": n_lights, "instanced_lights": n_inst,
                      "imported_geometry": imported_geometry,
                      "render_s": round(time.time() - t0, 2)}))


# --------------------------------------------------------------------------
# our side

def preview_render(stage, variant, size, lobe="cosine", sphere=SPHERE, camera=CAMERA):
    import numpy as np
    from envydepth_usd import usd
    from envydepth_usd.imagefile import read_image
    from envydepth_usd.lights import LightSet
    from envydepth_usd import render as R

    c = usd.read_stage(stage)
    residual, _ = read_image(c.residual_path)
    lights = LightSet.concatenate(list(usd.read_stage_lights(stage, variant).values()))
    sph = R.TestSphere(tuple(sphere["centre"]), sphere["radius"], (sphere["albedo"],) * 3)
    cam = R.Camera(tuple(camera["eye"]), tuple(camera["target"]), camera["fov_deg"])
    scene = R.Scene([sph])
    img = R.render(scene, R.Lighting(dome=residual, samples=4096, lights=lights, lobe=lobe), cam,
                   np.zeros_like(residual), size, size)
    eye, d = R.camera_rays(cam, size, size)
    _, obj = R.intersect_scene(eye, d, scene)
    return img, (obj == 0).reshape(size, size), len(lights)


def compare(ours, theirs, mask, rim=2):
    import numpy as np
    from scipy.ndimage import binary_erosion
    from envydepth_usd.lights import LUMINANCE
    m = binary_erosion(mask, iterations=rim)         # silhouette pixels are partial in Cycles
    a = ours[m] @ LUMINANCE
    b = theirs[m] @ LUMINANCE
    ok = a > 1e-3 * a.max()
    ratio = float(b.sum() / a.sum())
    rel = (b[ok] - a[ok]) / a[ok]
    return ratio, float(np.sqrt(np.mean(rel ** 2))), int(m.sum())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", nargs="+", default=list(CASES), choices=CASES,
                    help="light variants to render, and/or as-is (default: all)")
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--lights", type=int, default=1024)
    ap.add_argument("--keep", type=Path, default=None, help="folder to keep the renders in")
    args = ap.parse_args(argv)
    if not BLENDER_PY.is_file():
        sys.exit(f"error: {BLENDER_PY} not found; create it with: python3 -m venv "
                 ".venv-blender && .venv-blender/bin/pip install bpy==5.0.1")
    sys.path.insert(0, str(REPO))
    import numpy as np
    from envydepth_usd import usd  # noqa: F401  (schema before any stage)
    from envydepth_usd.annotations import load_annotations
    from envydepth_usd.imagefile import read_image, write_exr
    from envydepth_usd.pipeline import extract
    from envydepth_usd.resources import sample_dir

    folder = Path(args.keep or tempfile.mkdtemp(prefix="cycles-"))
    folder.mkdir(parents=True, exist_ok=True)
    rec = extract(load_annotations(sample_dir("room") / "room_256.json"))
    rows = []
    for case in args.variant:
        as_is = case == "as-is"
        variant = usd.author.DEFAULT_VARIANT if as_is else case
        sphere, camera = (CENTRE_SPHERE, CENTRE_CAMERA) if as_is else (SPHERE, CAMERA)
        stage = folder / f"room_{case}.usda"
        usd.write_stage(rec, stage, lights=args.lights)
        if not as_is:
            _select_variant(stage, variant)
        ours, mask, n = preview_render(stage, variant, args.size, sphere=sphere, camera=camera)
        write_exr(folder / f"preview_{case}.exr", ours.astype(np.float32))
        # SphereLight variants as a renderer that drops the shaping focus
        # sees them (Blender's importer makes them 180-degree spot lights)
        hemi = (preview_render(stage, variant, args.size, "hemisphere", sphere, camera)[0]
                if variant != "disks" else None)
        job = {"stage": str(stage), "sphere": sphere, "camera": camera, "as_is": as_is,
               "samples": args.samples, "size": args.size,
               "out": str(folder / f"cycles_{case}.exr")}
        r = subprocess.run([str(BLENDER_PY), __file__, "--blender", json.dumps(job)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(f"Blender failed on {case}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
        info = json.loads([ln for ln in r.stdout.splitlines() if ln.startswith("{")][-1])
        theirs, _ = read_image(job["out"])
        ratio, rms, npx = compare(ours, theirs[..., :3], mask)
        h_txt = "—"
        if hemi is not None:
            h_ratio, h_rms, _ = compare(hemi, theirs[..., :3], mask)
            h_txt = f"{h_ratio:.3f} / {h_rms:.1%}"
        rows.append(f"| {case} | {n} | {info['lights']} / {info['instanced_lights']} "
                    f"| {info['imported_geometry']} | {ratio:.3f} | {rms:.1%} | {h_txt} | {npx} | "
                    f"{info['render_s']:.1f} |")
        print(rows[-1], flush=True)
    print("\n| variant | lights in the stage | Blender light objects / light instances "
          "in its depsgraph | meshes and point clouds imported | Cycles / preview "
          "(mean luminance) | per-pixel RMS difference | same, preview with focus ignored "
          "| sphere pixels | Cycles render (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    print("\n".join(rows))
    print(f"renders in {folder}")


def _select_variant(stage, variant):
    """Author the variant selection in the file (Blender reads the file)."""
    from pxr import Usd
    st = Usd.Stage.Open(str(stage))
    for prim in st.Traverse():
        if prim.GetName() == "Lights":
            prim.GetVariantSets().GetVariantSet("lightRepresentation").SetVariantSelection(variant)
    st.GetRootLayer().Save()


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--blender":
        blender_main(json.loads(sys.argv[2]))
    else:
        main()
