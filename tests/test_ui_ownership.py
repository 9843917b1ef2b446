"""What the layer list says each layer owns, against counts made by hand."""

from __future__ import annotations

import numpy as np

from envydepth_usd.colour import luminance
from envydepth_usd.latlong import pixel_solid_angles
from envydepth_usd.ui.ownership import (SWALLOW_SHARE, hover_text, layer_ownership,
                                        preview_weights)


def test_preview_weights_are_the_probe_sums():
    rng = np.random.default_rng(3)
    rad = rng.uniform(0, 5, (48, 96, 3)).astype(np.float32)
    power, area = preview_weights(rad, (16, 32))
    omega = pixel_solid_angles(48, 96)
    y = luminance(rad).astype(np.float64)
    assert np.isclose(area.sum(), 4 * np.pi)
    np.testing.assert_allclose(power.sum(), (y * omega).sum(), rtol=1e-6)
    # one preview pixel is the sum over its 3x3 probe pixels
    np.testing.assert_allclose(power[5, 7], (y * omega)[15:18, 21:24].sum(), rtol=1e-6)
    np.testing.assert_allclose(area[5, 7], omega[15:18, 21:24].sum(), rtol=1e-12)
    # a width that does not divide: every probe pixel counted once
    power, area = preview_weights(rad, (20, 40))
    assert np.isclose(area.sum(), 4 * np.pi)
    np.testing.assert_allclose(power.sum(), (y * omega).sum(), rtol=1e-6)


def _scene():
    """Two layers on a 20x40 preview: 'floor' selects everything (include
    strokes only), 'ceiling' is painted in the top rows."""
    h, w = 20, 40
    sel = np.zeros((2, h, w), bool)
    sel[0] = True
    sel[1, :5] = True
    seeds = np.zeros((2, h, w), np.float32)
    seeds[0, 16:18] = 1
    seeds[1, 1:3, 5:15] = 1
    owner = np.where(sel[0], 0, np.where(sel[1], 1, -1))
    power = np.ones((h, w))
    power[:5] = 3.0                        # the top rows are brighter
    area = np.ones((h, w))
    return owner, sel, seeds, power, area


def test_a_layer_behind_one_that_takes_everything_is_told_why():
    owner, sel, seeds, power, area = _scene()
    own = layer_ownership(owner, sel, seeds, power, area, ["floor", "ceiling"])
    assert [o.pixels for o in own] == [800, 0]
    assert np.isclose(own[0].power, 1.0) and own[1].power == 0.0
    assert own[1].include == 20 and own[1].taken == 20 and own[1].taken_by == 0
    assert own[1].warning.startswith("owns nothing: layer 'floor', earlier in the list, "
                                     "takes all of what its include strokes touch")
    assert "Paint exclude strokes on 'floor' over 'ceiling'" in own[1].warning
    assert own[0].warning.startswith("selects 100% of the sphere")
    assert SWALLOW_SHARE < 1.0


def test_owned_counts_and_power_shares():
    owner, sel, seeds, power, area = _scene()
    sel[0, :5] = False                      # the floor now stops below the ceiling
    seeds[0, 3] = -1
    owner = np.where(sel[0], 0, np.where(sel[1], 1, -1))
    own = layer_ownership(owner, sel, seeds, power, area, ["floor", "ceiling"])
    assert [o.pixels for o in own] == [600, 200]
    total = 600 * 1.0 + 200 * 3.0
    assert np.isclose(own[0].power, 600 / total) and np.isclose(own[1].power, 600 / total)
    assert np.isclose(own[1].area, 0.25)
    assert [o.warning for o in own] == [None, None]
    # half the ceiling's strokes taken: named, with the share
    sel[0, :2] = True
    seeds[0, 3] = 0
    owner = np.where(sel[0], 0, np.where(sel[1], 1, -1))
    own = layer_ownership(owner, sel, seeds, power, area, ["floor", "ceiling"])
    assert own[1].taken == 10 and own[1].pixels == 120
    assert own[1].warning is None                       # half is not most
    sel[0, :3] = True
    owner = np.where(sel[0], 0, np.where(sel[1], 1, -1))
    own = layer_ownership(owner, sel, seeds, power, area, ["floor", "ceiling"])
    assert own[1].warning.startswith("owns only 80 px: layer 'floor', earlier in the list, "
                                     "takes all")


def test_layers_without_include_strokes():
    owner, sel, seeds, power, area = _scene()
    seeds[1] = np.where(seeds[1] > 0, -1, 0)
    own = layer_ownership(owner, sel, seeds, power, area, ["floor", "ceiling"])
    assert own[1].warning.startswith("owns nothing: it has only exclude strokes")
    own = layer_ownership(np.full((20, 40), -1), None, None, power, area, ["a"])
    assert own[0].pixels == 0 and own[0].warning.startswith("no strokes yet")


def test_hover_text_names_the_owner_and_each_value():
    owner, sel, seeds, power, area = _scene()
    values = np.stack([np.full((4, 8), 0.8), np.full((4, 8), 0.3)])
    values[1, 0, 1] = 0.9
    text = hover_text(owner, sel, values, seeds, ["floor", "ceiling"], 1, 6)
    assert text == "owner: 'floor' · floor: 0.8 ✓ · ceiling: include stroke"
    text = hover_text(owner, sel, values, seeds, ["floor", "ceiling"], 4, 6)
    assert text == "owner: 'floor' · floor: 0.8 ✓ · ceiling: 0.9 ✓"     # cell (0, 1)
    text = hover_text(np.full((20, 40), -1), None, values, None, ["floor", "ceiling"], 10, 30)
    assert text.startswith("owner: none")
