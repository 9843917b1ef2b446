"""Blender/Cycles as an independent USD consumer: render an exported stage and
compare with the preview renderer (not part of the test run).

Set-up, once (bpy 5.0.1 needs Python 3.11 and its own venv: never mix its
bundled pxr with usd-core in one process)::

    python3 -m venv .venv-blender && .venv-blender/bin/pip install bpy==5.0.1

Run::

    .venv/bin/python benchmarks/validate_cycles.py [--variant disks spheres instanced as-is
                                                    distant-light sun emissive]
                                                   [--samples 256] [--size 96] [--no-sun-fix]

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

The ``emissive`` case selects the ``representation`` variant ``emissive``
(textured proxies, the filled dome, every light inactive): the diffuse
sphere as above plus a mirror sphere beside it, rendered by the preview
(:mod:`envydepth_usd.proxy_light`: the proxies light and occlude) and by
Cycles with the imported meshes kept (they are the lights now), the diffuse
sphere invisible to glossy rays (the preview's mirror reflects the
environment only). Compared: each sphere's pixels; reported: what the
importer makes of the emissive material (node types, emission input, the
texture's colour space), the light objects and meshes it creates.

The ``distant-light`` case measures how the importer reads a UsdLux
DistantLight: hand-authored stages, one DistantLight each (intensity,
exposure, colour, angle, normalize varied, +Z toward a known direction),
each imported into an empty scene, the Sun lamp's properties read back and a
white diffuse plane facing the sun rendered (black world, direct light
only), whose radiance times pi is the irradiance Cycles delivers; against
UsdLux's: ``intensity 2^exposure colour``, times ``pi sin^2(angle / 2)``
without normalize.

The ``sun`` case is a real sunny probe: the bundled ``city`` sample
(blender-data's CC0 ``city.exr``) extracted, its sun a DistantLight, the
stage written with its default variant; a diffuse sphere at the probe
centre, rendered by the preview (the stage's lights, residual dome and sun)
and by Cycles twice: the stage imported as is, and with the import fix for
the Sun lamp applied (``--no-sun-fix`` leaves only the first), see
benchmarks/README.md.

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
CASES = ("disks", "spheres", "instanced", "as-is", "distant-light", "sun", "emissive")
#: The "emissive" case's mirror sphere, beside the diffuse one.
MIRROR_SPHERE = {"centre": [0.45, -0.4, -0.3], "radius": 0.18}
#: Hand-authored DistantLights: what Blender's importer makes of each input.
DISTANT_LIGHTS = (
    {"name": "normalize off, 0.53 deg", "intensity": 1.0, "normalize": False, "angle": 0.53},
    {"name": "normalize on, 0.53 deg", "intensity": 1.0, "normalize": True, "angle": 0.53},
    {"name": "normalize off, 5 deg", "intensity": 1.0, "normalize": False, "angle": 5.0},
    {"name": "normalize on, 5 deg", "intensity": 1.0, "normalize": True, "angle": 5.0},
    {"name": "normalize on, 5 deg, exposure 1, colour", "intensity": 2.0, "normalize": True,
     "angle": 5.0, "exposure": 1.0, "color": (1.0, 0.5, 0.25)},
    {"name": "normalize on, angle 0", "intensity": 3.0, "normalize": True, "angle": 0.0},
    {"name": "normalize on, angle not authored", "intensity": 3.0, "normalize": True,
     "angle": None},
    {"name": "normalize not authored, 5 deg", "intensity": 1.0, "normalize": None, "angle": 5.0},
)
#: The direction of the hand-authored lights' +Z (USD, toward the sun).
DISTANT_DIRECTION = (0.3, 0.8, 0.52)


# --------------------------------------------------------------------------
# Blender side (runs in .venv-blender; imports only bpy and the stdlib)

def diffuse_material(bpy, name: str, albedo: float, roughness: float | None = None):
    """A material of one grey Diffuse BSDF (in Blender; nothing else in its tree)."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    for nd in list(nt.nodes):
        nt.nodes.remove(nd)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    dif = nt.nodes.new("ShaderNodeBsdfDiffuse")
    dif.inputs["Color"].default_value = (albedo,) * 3 + (1.0,)
    if roughness is not None:
        dif.inputs["Roughness"].default_value = roughness
    nt.links.new(dif.outputs["BSDF"], out.inputs["Surface"])
    return mat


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
    if job.get("sun_fix"):
        fix_suns(bpy)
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
    if job.get("only_sun"):
        for o in list(bpy.data.objects):
            if o.type == "LIGHT" and o.data.type != "SUN":
                bpy.data.objects.remove(o, do_unlink=True)
        sc.world.use_nodes = True
        for nd in sc.world.node_tree.nodes:
            if nd.type == "BACKGROUND":
                nd.inputs["Strength"].default_value = 0.0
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
    sphere.data.materials.append(diffuse_material(bpy, "diffuse", s["albedo"], roughness=0.0))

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


def blender_emissive(job: dict) -> None:
    """The ``emissive`` case in Blender: import, keep the proxies, report
    their material, add the diffuse and the mirror sphere, render."""
    import math
    import bpy
    from mathutils import Vector

    def b(p):                       # USD Y-up -> Blender Z-up
        return Vector((p[0], -p[2], p[1]))

    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.world = bpy.data.worlds.new("World")
    bpy.ops.wm.usd_import(filepath=job["stage"])
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    materials = {}
    for o in meshes:
        for slot in o.material_slots:
            m = slot.material
            if m is None or m.name in materials or not m.use_nodes:
                continue
            nodes = sorted({nd.type for nd in m.node_tree.nodes})
            info = {"nodes": nodes}
            for nd in m.node_tree.nodes:
                if nd.type == "BSDF_PRINCIPLED":
                    em = nd.inputs["Emission Color"]
                    info["emission_linked_from"] = [lk.from_node.type for lk in em.links]
                    info["emission_strength"] = nd.inputs["Emission Strength"].default_value
                    info["base_color"] = list(nd.inputs["Base Color"].default_value)[:3]
                    info["roughness"] = nd.inputs["Roughness"].default_value
                elif nd.type == "TEX_IMAGE" and nd.image is not None:
                    info["colorspace"] = nd.image.colorspace_settings.name
                    info["interpolation"] = nd.interpolation
                    info["extension"] = nd.extension
            materials[m.name] = info
    n_lights = sum(1 for o in bpy.data.objects if o.type == "LIGHT")
    n_faces = sum(len(o.data.polygons) for o in meshes)

    s = job["sphere"]
    bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=s["radius"],
                                         location=b(s["centre"]))
    bpy.ops.object.shade_smooth()
    diffuse = bpy.context.active_object
    diffuse.data.materials.append(diffuse_material(bpy, "diffuse", s["albedo"], roughness=0.0))
    diffuse.visible_glossy = False
    m = job["mirror"]
    bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=m["radius"],
                                         location=b(m["centre"]))
    bpy.ops.object.shade_smooth()
    mat = bpy.data.materials.new("mirror")
    mat.use_nodes = True
    nt = mat.node_tree
    for nd in list(nt.nodes):
        nt.nodes.remove(nd)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    gl = nt.nodes.new("ShaderNodeBsdfGlossy")
    gl.inputs["Color"].default_value = (job["mirror_reflectance"],) * 3 + (1.0,)
    gl.inputs["Roughness"].default_value = 0.0
    nt.links.new(gl.outputs["BSDF"], out.inputs["Surface"])
    bpy.context.active_object.data.materials.append(mat)

    c = job["camera"]
    cam_data = bpy.data.cameras.new("cam")
    cam_data.angle = math.radians(c["fov_deg"])
    cam_data.sensor_fit = "HORIZONTAL"
    cam = bpy.data.objects.new("cam", cam_data)
    sc.collection.objects.link(cam)
    cam.location = b(c["eye"])
    cam.rotation_euler = (b(c["target"]) - b(c["eye"])).to_track_quat("-Z", "Y").to_euler()
    sc.camera = cam
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = job["samples"]
    sc.cycles.use_denoising = False
    sc.cycles.max_bounces = 0          # direct light only, like the preview
    sc.cycles.light_sampling_threshold = 0.0
    sc.view_settings.view_transform = "Standard"
    sc.render.resolution_x = sc.render.resolution_y = job["size"]
    sc.render.resolution_percentage = 100
    sc.render.image_settings.file_format = "OPEN_EXR"
    sc.render.image_settings.color_depth = "32"
    sc.render.filepath = job["out"]
    t0 = time.time()
    bpy.ops.render.render(write_still=True)
    print(json.dumps({"lights": n_lights, "meshes": len(meshes), "faces": n_faces,
                      "materials": materials, "render_s": round(time.time() - t0, 2)}))


def fix_suns(bpy):
    """What a user runs after importing an EnvyDepth stage into Blender 5.0.1
    (measured by the ``distant-light`` case): the importer makes a
    DistantLight a Sun lamp of strength 4 x intensity and of twice its
    angle; this gives it back the stage's irradiance and angular diameter."""
    for o in bpy.data.objects:
        if o.type == "LIGHT" and o.data.type == "SUN":
            o.data.energy /= 4.0
            o.data.angle /= 2.0


def blender_distant(job: dict) -> None:
    """Import each hand-authored DistantLight stage, read the Sun lamp back
    and render a white diffuse plane facing it: the irradiance Cycles
    delivers is pi times the plane's radiance."""
    import math
    import bpy
    from mathutils import Vector

    rows = []
    for case in job["cases"]:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        sc = bpy.context.scene
        sc.world = bpy.data.worlds.new("World")
        bpy.ops.wm.usd_import(filepath=case["stage"])
        (lamp,) = [o for o in bpy.data.objects if o.type == "LIGHT"]
        d = case["direction"]
        toward = Vector((d[0], -d[2], d[1])).normalized()
        z = (lamp.matrix_world.to_3x3() @ Vector((0.0, 0.0, 1.0))).normalized()
        sc.world.use_nodes = True
        for nd in sc.world.node_tree.nodes:
            if nd.type == "BACKGROUND":
                nd.inputs["Strength"].default_value = 0.0
        bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0.0, 0.0, 0.0))
        plane = bpy.context.active_object
        plane.rotation_euler = toward.to_track_quat("Z", "Y").to_euler()
        plane.data.materials.append(diffuse_material(bpy, "white", 1.0))
        cam_data = bpy.data.cameras.new("cam")
        cam_data.angle = math.radians(10.0)
        cam = bpy.data.objects.new("cam", cam_data)
        sc.collection.objects.link(cam)
        cam.location = toward * 3.0
        cam.rotation_euler = (-toward).to_track_quat("-Z", "Y").to_euler()
        sc.camera = cam
        sc.render.engine = "CYCLES"
        sc.cycles.device = "CPU"
        sc.cycles.samples = 64
        sc.cycles.use_denoising = False
        sc.cycles.max_bounces = 0
        sc.view_settings.view_transform = "Standard"
        sc.render.resolution_x = sc.render.resolution_y = 16
        sc.render.image_settings.file_format = "OPEN_EXR"
        sc.render.image_settings.color_depth = "32"
        sc.render.filepath = case["out"]
        bpy.ops.render.render(write_still=True)
        px = list(bpy.data.images.load(case["out"]).pixels)
        n = len(px) // 4
        E = [math.pi * sum(px[4 * i + k] for i in range(n)) / n for k in range(3)]
        rows.append({"lamp": lamp.data.type, "energy": lamp.data.energy,
                     "angle_deg": math.degrees(lamp.data.angle),
                     "color": list(lamp.data.color),
                     "exposure": getattr(lamp.data, "exposure", None),
                     "normalize": getattr(lamp.data, "normalize", None),
                     "direction_error_deg": math.degrees(z.angle(toward)), "E": E})
    print(json.dumps(rows))


# --------------------------------------------------------------------------
# our side

def preview_render(stage, variant, size, lobe="cosine", sphere=SPHERE, camera=CAMERA,
                   only_sun=False):
    """The preview's image of the sphere under the stage's lights (that
    variant, read back), its residual dome and its DistantLights (the sun
    alone with ``only_sun``)."""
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
    lighting = (R.Lighting(suns=tuple(c.suns), sun_samples=64) if only_sun else
                R.Lighting(dome=residual, samples=4096, lights=lights, lobe=lobe,
                           suns=tuple(c.suns), sun_samples=64))
    img = R.render(scene, lighting, cam, np.zeros_like(residual), size, size)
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


def run_blender(flag, job, what):
    """Run this file in Blender's venv; its last JSON line."""
    r = subprocess.run([str(BLENDER_PY), __file__, flag, json.dumps(job)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"Blender failed on {what}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return json.loads([ln for ln in r.stdout.splitlines() if ln.startswith(("{", "["))][-1])


def author_distant_light(path, case):
    """A stage holding one DistantLight as ``case`` says, +Z toward
    :data:`DISTANT_DIRECTION`."""
    from pxr import Gf, Usd, UsdGeom, UsdLux
    st = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(st, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(st, 1.0)
    light = UsdLux.DistantLight.Define(st, "/Sun")
    light.CreateIntensityAttr(case["intensity"])
    if case.get("exposure") is not None:
        light.CreateExposureAttr(case["exposure"])
    if case.get("color") is not None:
        light.CreateColorAttr(Gf.Vec3f(*case["color"]))
    if case["normalize"] is not None:
        light.CreateNormalizeAttr(case["normalize"])
    if case["angle"] is not None:
        light.CreateAngleAttr(case["angle"])
    rot = Gf.Rotation(Gf.Vec3d(0, 0, 1), Gf.Vec3d(*DISTANT_DIRECTION).GetNormalized())
    UsdGeom.Xformable(light).AddTransformOp().Set(Gf.Matrix4d().SetRotate(rot))
    st.GetRootLayer().Save()


def usdlux_irradiance(case):
    """UsdLux's irradiance at normal incidence: ``intensity 2^exposure
    colour``, times the disk's ``pi sin^2(angle / 2)`` without normalize
    (the radiance is then the intensity); the angle's fallback is 0.53."""
    import math
    e = case["intensity"] * 2.0 ** (case.get("exposure") or 0.0)
    if not case["normalize"]:
        angle = 0.53 if case["angle"] is None else case["angle"]
        e *= math.pi * math.sin(math.radians(angle) / 2) ** 2
    return [e * c for c in (case.get("color") or (1.0, 1.0, 1.0))]


def distant_light_rows(folder):
    import math
    jobs = []
    for i, case in enumerate(DISTANT_LIGHTS):
        stage = folder / f"distant_{i}.usda"
        author_distant_light(stage, case)
        jobs.append({"stage": str(stage), "direction": list(DISTANT_DIRECTION),
                     "out": str(folder / f"distant_{i}.exr")})
    got = run_blender("--blender-distant", {"cases": jobs}, "distant-light")
    rows = []
    for case, lamp in zip(DISTANT_LIGHTS, got):
        want = usdlux_irradiance(case)
        col = case.get("color") or (1.0, 1.0, 1.0)
        angle = "—" if case["angle"] is None else f"{case['angle']:g}"
        norm = {None: "—", True: "on", False: "off"}[case["normalize"]]
        rows.append(f"| {case['intensity']:g} / {case.get('exposure') or 0:g} / "
                    f"({', '.join(f'{c:g}' for c in col)}) / {angle} / {norm} "
                    f"| {lamp['lamp']} {lamp['energy']:g} / {lamp['exposure']:g} / "
                    f"({', '.join(f'{c:g}' for c in lamp['color'])}) / {lamp['angle_deg']:.3g} / "
                    f"{'on' if lamp['normalize'] else 'off'} | {lamp['direction_error_deg']:.2g} "
                    f"| {lamp['E'][0]:.5g} | {want[0]:.5g} | {lamp['E'][0] / want[0]:.3f} "
                    f"| {math.log2(lamp['E'][0] / want[0]):+.2f} |")
        print(rows[-1], flush=True)
    head = ("| authored: intensity / exposure / colour / angle (deg) / normalize | Blender lamp: "
            "strength / exposure / colour / angle (deg) / normalize | direction error (deg) "
            "| Cycles irradiance (R) | UsdLux irradiance (R) | Cycles / UsdLux | log2 |\n"
            "| --- | --- | --- | --- | --- | --- | --- |")
    return head, rows


def sun_rows(args, folder, size):
    """The city sample's stage, a sphere at the probe centre: preview against
    Cycles, the stage imported as is and with the Sun lamp fixed, the whole
    lighting and the sun alone."""
    import numpy as np
    from envydepth_usd import usd
    from envydepth_usd.annotations import load_annotations
    from envydepth_usd.imagefile import read_image, write_exr
    from envydepth_usd.pipeline import extract
    from envydepth_usd.resources import sample_annotations

    rec = extract(load_annotations(sample_annotations("city")))
    if not rec.suns:
        sys.exit("the city sample gave no sun: nothing to check")
    stage = folder / "city_sun.usdc"
    usd.write_stage(rec, stage, lights=args.lights)
    variant = usd.author.DEFAULT_VARIANT
    rows = []
    for only_sun in (False, True):
        ours, mask, n = preview_render(stage, variant, size, sphere=CENTRE_SPHERE,
                                       camera=CENTRE_CAMERA, only_sun=only_sun)
        what = "sun alone" if only_sun else "all"
        write_exr(folder / f"preview_sun_{what.replace(' ', '_')}.exr", ours.astype(np.float32))
        for fix in (False, True) if args.sun_fix else (False,):
            job = {"stage": str(stage), "sphere": CENTRE_SPHERE, "camera": CENTRE_CAMERA,
                   "as_is": True, "sun_fix": fix, "only_sun": only_sun,
                   "samples": args.samples, "size": size,
                   "out": str(folder / f"cycles_sun_{what.replace(' ', '_')}_{int(fix)}.exr")}
            info = run_blender("--blender", job, "sun")
            theirs, _ = read_image(job["out"])
            ratio, rms, npx = compare(ours, theirs[..., :3], mask)
            sun = rec.suns[0]
            rows.append(f"| {what} | {'fixed (strength / 4, angle / 2)' if fix else 'as is'} "
                        f"| {sun.angle:.2f}° | {sun.power_share:.1%} | {info['lights']} "
                        f"| {ratio:.3f} | {rms:.1%} | {npx} | {info['render_s']:.1f} |")
            print(rows[-1], flush=True)
    head = ("| lighting | Sun lamp | sun angle | sun's share of the probe's power | Blender light "
            "objects | Cycles / preview (mean luminance) | per-pixel RMS difference "
            "| sphere pixels | Cycles render (s) |\n| --- | --- | --- | --- | --- | --- | --- "
            "| --- | --- |")
    return head, rows


def emissive_rows(args, folder, size, rec):
    """The room's stage with the ``emissive`` variant selected: the diffuse
    sphere and a mirror, the preview against Cycles."""
    import numpy as np
    from envydepth_usd import render as R
    from envydepth_usd import usd
    from envydepth_usd.imagefile import read_image, write_exr
    from envydepth_usd.proxy_light import proxy_scene

    stage = folder / "room_emissive.usda"
    usd.write_stage(rec, stage, lights=args.lights, representation="emissive")
    c = usd.read_stage(stage, emissive=True)
    proxies = proxy_scene(c.emissive)
    reflectance = 0.9
    sph = R.TestSphere(tuple(SPHERE["centre"]), SPHERE["radius"], (SPHERE["albedo"],) * 3)
    mir = R.TestSphere(tuple(MIRROR_SPHERE["centre"]), MIRROR_SPHERE["radius"], (0.0,) * 3,
                       mirror=reflectance)
    cam = R.Camera(tuple(CAMERA["eye"]), tuple(CAMERA["target"]), CAMERA["fov_deg"])
    scene = R.Scene([sph, mir])
    lighting = R.Lighting(suns=tuple(c.suns), sun_samples=64, proxies=proxies,
                          environment=proxies.dome, proxy_samples=8192, proxy_emitters=8192)
    t0 = time.perf_counter()
    ours = R.render(scene, lighting, cam, np.zeros_like(proxies.dome), size, size)
    preview_s = time.perf_counter() - t0
    write_exr(folder / "preview_emissive.exr", ours.astype(np.float32))
    eye, d = R.camera_rays(cam, size, size)
    _, obj = R.intersect_scene(eye, d, scene)
    job = {"stage": str(stage), "sphere": SPHERE, "mirror": MIRROR_SPHERE,
           "mirror_reflectance": reflectance, "camera": CAMERA, "samples": args.samples,
           "size": size, "out": str(folder / "cycles_emissive.exr")}
    info = run_blender("--blender-emissive", job, "emissive")
    theirs, _ = read_image(job["out"])
    from scipy.ndimage import binary_erosion
    from envydepth_usd.lights import LUMINANCE
    rows = []
    for k, what in enumerate(("diffuse sphere", "mirror sphere")):
        mask = (obj == k).reshape(size, size)
        ratio, rms, npx = compare(ours, theirs[..., :3], mask)
        inner = binary_erosion(mask, iterations=2)
        per_px = (theirs[..., :3][inner] @ LUMINANCE) / np.maximum(ours[inner] @ LUMINANCE, 1e-12)
        q1, med, q3 = np.percentile(per_px, [25, 50, 75])
        rows.append(f"| {what} | {info['meshes']} meshes, {info['faces']} faces / "
                    f"{info['lights']} | {ratio:.3f} | {med:.3f} ({q1:.3f}–{q3:.3f}) | {rms:.1%} "
                    f"| {npx} | {info['render_s']:.1f} | {preview_s:.1f} |")
        print(rows[-1], flush=True)
    for name, m in info["materials"].items():
        print(f"material {name}: {json.dumps(m)}")
    head = ("| emissive variant | imported meshes / light objects | Cycles / preview (mean "
            "luminance) | per pixel: median (quartiles) | per-pixel RMS difference | sphere "
            "pixels | Cycles render (s) | preview render (s) |\n"
            "| --- | --- | --- | --- | --- | --- | --- | --- |")
    return head, rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", nargs="+", default=list(CASES), choices=CASES,
                    help="light variants to render, and/or as-is, distant-light, sun "
                         "(default: all)")
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--lights", type=int, default=1024)
    ap.add_argument("--no-sun-fix", dest="sun_fix", action="store_false",
                    help="sun case: render the stage only as Blender imports it")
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
    tables = []
    if "distant-light" in args.variant:
        tables.append(distant_light_rows(folder))
    if "sun" in args.variant:
        tables.append(sun_rows(args, folder, args.size))
    rooms = [c for c in args.variant if c not in ("distant-light", "sun")]
    rec = extract(load_annotations(sample_dir("room") / "room_256.json")) if rooms else None
    if "emissive" in rooms:
        tables.append(emissive_rows(args, folder, args.size, rec))
        rooms.remove("emissive")
    rows = []
    for case in rooms:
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
        info = run_blender("--blender", job, case)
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
    if rows:
        tables.append(("| variant | lights in the stage | Blender light objects / light instances "
                       "in its depsgraph | meshes and point clouds imported | Cycles / preview "
                       "(mean luminance) | per-pixel RMS difference | same, preview with focus "
                       "ignored | sphere pixels | Cycles render (s) |\n"
                       "| --- | --- | --- | --- | --- | --- | --- | --- | --- |", rows))
    for head, body in tables:
        print("\n" + head)
        print("\n".join(body))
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
    elif len(sys.argv) > 2 and sys.argv[1] == "--blender-distant":
        blender_distant(json.loads(sys.argv[2]))
    elif len(sys.argv) > 2 and sys.argv[1] == "--blender-emissive":
        blender_emissive(json.loads(sys.argv[2]))
    else:
        main()
