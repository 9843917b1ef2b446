"""The original EnvyDepth VPL text format and ``envydepth export-vpls``."""

import numpy as np
import pytest

from envydepth_usd.cli import main
from envydepth_usd.errors import InputError
from envydepth_usd.usd import write_stage
from envydepth_usd.vplfile import SPHERE_RADIUS, format_vpls, parse_vpls

from test_usd_stage import make_recon


def test_format_is_what_the_mitsuba_builder_reads():
    p = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -2.0]])
    n = np.array([[0.0, 1.0, 0.0], [0.0, 0.6, 0.8]])
    I = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    text = format_vpls(p, n, I)
    lines = text.splitlines()
    # the reader: int(line0.split(' ')[1]) lights, then 4 lines each, fields by ' '
    assert lines[0] == "NVPLS: 2"
    vpls = [line.split(" ") for line in lines]
    assert int(vpls[0][1]) * 4 == len(lines) - 1
    for k, i in enumerate(range(1, 8, 4)):
        assert vpls[i][0] == f"pos_{k}:" and len(vpls[i]) == 4
        assert vpls[i + 2][0] == f"col_{k}:" and float(vpls[i + 3][1]) == 1.0
    back = parse_vpls(text)
    np.testing.assert_allclose(back["positions"], p)
    np.testing.assert_allclose(back["normals"], n)
    # an isotropic sphere of radius r and radiance col has intensity pi r^2 col,
    # which equals the VPL's toward the probe: I cos(theta_c)
    cos = np.array([1.0, 0.8])
    np.testing.assert_allclose(np.pi * SPHERE_RADIUS ** 2 * back["colours"],
                               I * cos[:, None], rtol=1e-8)


def test_parse_errors():
    with pytest.raises(InputError, match="NVPLS"):
        parse_vpls("hello\n")
    with pytest.raises(InputError, match="lines after it"):
        parse_vpls("NVPLS: 2\npos_0: 0 0 0\n")


def test_export_vpls_cli(tmp_path, capsys):
    recon = make_recon(tmp_path)
    stage = write_stage(recon, tmp_path / "room.usdc")
    out = tmp_path / "vpls.txt"
    assert main(["-q", "export-vpls", str(stage), "-o", str(out)]) == 0
    back = parse_vpls(out.read_text())
    vpls = [lr.vpls for lr in recon.local_layers if len(lr.vpls)]
    np.testing.assert_allclose(back["positions"], np.concatenate([v.positions for v in vpls]),
                               rtol=1e-6, atol=1e-6)
    assert main(["-q", "export-vpls", str(stage), "-o", str(out), "--layer", "floor",
                 "--lights", "7"]) == 0
    assert len(parse_vpls(out.read_text())["positions"]) == 7
    capsys.readouterr()
    assert main(["-q", "export-vpls", str(stage), "-o", str(out), "--layer", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "'nope'" in err and "'floor'" in err
    assert main(["-q", "export-vpls", str(tmp_path / "missing.usda"), "-o", str(out)]) == 2
    with pytest.raises(SystemExit) as e:
        main(["-q", "export-vpls", str(stage), "-o", str(out), "--lights", "0"])
    assert e.value.code == 2
