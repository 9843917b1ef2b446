"""``envydepth preview``: the IBL-versus-local comparison of a stage."""

import numpy as np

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
    assert img.shape == (24 + 22, 2 * 40 + 4, 3)
    left, right = img[22:, :40], img[22:, 44:]
    assert left.std() > 0 and right.std() > 0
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
