"""``envydepth preview``: the IBL-versus-local comparison of a stage."""

import numpy as np
import pytest

from envydepth_usd.cli import main
from envydepth_usd.imagefile import read_image
from envydepth_usd.preview import floor_height, original_probe
from envydepth_usd.usd import read_stage, write_stage

from test_usd_stage import make_recon


def test_original_probe_is_rebuilt_exactly(tmp_path):
    recon = make_recon(tmp_path)
    stage = write_stage(recon, tmp_path / "room.usdc")
    c = read_stage(stage)
    residual, _ = read_image(c.residual_path)
    probe = original_probe(residual, list(c.layers.values()))
    np.testing.assert_allclose(probe, recon.radiance, rtol=1e-5)
    assert floor_height(c.annotations) == -1.0


def test_preview_cli(tmp_path, capsys):
    recon = make_recon(tmp_path)
    stage = write_stage(recon, tmp_path / "room.usdc", lights=40)
    out = tmp_path / "compare.png"
    args = ["-q", "preview", str(stage), "-o", str(out), "--width", "40", "--height", "24"]
    assert main(args) == 0
    img, _ = read_image(out)
    # plain IBL | lights | emissive (the stage holds both representations)
    assert img.shape == (24 + 22, 3 * 40 + 2 * 4, 3)
    for k in range(3):
        assert img[22:, k * 44:k * 44 + 40].std() > 0
    assert main(args + ["--variant", "spheres"]) == 0
    capsys.readouterr()
    # bad input: one error line each, exit 2
    assert main(["-q", "preview", str(stage), "-o", str(tmp_path / "c.jpg")]) == 2
    assert main(["-q", "preview", str(tmp_path / "none.usda"), "-o", str(out)]) == 2
    recon.layers = [lr for lr in recon.layers if not lr.is_local]
    distant_only = write_stage(recon, tmp_path / "sky.usda")
    assert main(["-q", "preview", str(distant_only), "-o", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3 and all(e.startswith("error: ") for e in err)
    assert "PNG" in err[0] and "not found" in err[1] and "no local layer" in err[2]


def test_preview_renders_the_stages_sun(tmp_path):
    """A stage with a DistantLight: the preview reads it back and adds, on
    both panels, the sun's light: at the test spheres' points facing it
    rho E / pi (Lambertian, albedo 0.8)."""
    from dataclasses import replace
    from envydepth_usd.lights import LUMINANCE
    from envydepth_usd.preview import preview_input, preview_stage, render_panels
    from envydepth_usd.reconstruction import DistantSource
    from envydepth_usd.render import camera_rays, default_camera, default_scene, intersect_scene
    recon = make_recon(tmp_path)
    d = np.array([0.0, 0.8, 0.6])
    E = np.array([40.0, 35.0, 30.0])
    # the sun took the probe pixel toward it (the dome keeps its radiance as the fill)
    from envydepth_usd.latlong import pixel_directions
    near = pixel_directions(*recon.radiance.shape[:2]) @ d
    took = near == near.max()
    recon.suns = [DistantSource(direction=d, angle=0.53, irradiance=E, power_share=0.5,
                                pixels=took, fill=recon.radiance[took].astype(np.float32))]
    stage = write_stage(recon, tmp_path / "sunny.usdc", lights=40)
    inp = preview_input(stage)
    (s,) = inp.suns
    np.testing.assert_allclose(s.irradiance, E, rtol=1e-5)
    np.testing.assert_allclose(s.direction, d, atol=1e-6)
    assert inp.label.endswith("+ sun")
    with_sun = render_panels(inp, 96, 60)
    without = render_panels(replace(inp, suns=[]), 96, 60)
    scene = default_scene(inp.ground)
    eye, rays = camera_rays(default_camera(scene), 96, 60)
    _, obj = intersect_scene(eye, rays, scene)
    diffuse = np.isin(obj, [i for i, sp in enumerate(scene.spheres)
                            if sp.specular == 0 and sp.mirror == 0])
    for a, b in zip(with_sun, without):
        added = (a - b).reshape(-1, 3) @ LUMINANCE
        assert added[diffuse].max() == pytest.approx(0.8 / np.pi * E @ LUMINANCE, rel=0.03)
        on_spheres = (obj >= 0) & (obj < len(scene.spheres))
        assert added[on_spheres].min() >= -1e-9 * added.max()
        # the shadow catcher shows the sun's shadows: darker behind the spheres
        ground = obj == len(scene.spheres)
        before = b.reshape(-1, 3)[ground] @ LUMINANCE
        assert (added[ground] < -0.3 * before).sum() > 10
    out = preview_stage(stage, tmp_path / "sunny.png", width=48, height=30)
    assert read_image(out)[0].shape == (30 + 22, 3 * 48 + 2 * 4, 3)
