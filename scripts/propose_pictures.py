"""Redraw the README's pictures of ``envydepth propose``: for blender-data's
``courtyard.exr`` (the bundled sample's hand annotation) and ``interior.exr``
(``benchmarks/annotations/interior.json``), the hand annotation (left) against
the proposal (right), with the camera height of the hand annotation's floor:
selections over the probe (hatched: distant) above the IBL-versus-local
preview of each stage. Probes reduced to 512x256.

    .venv/bin/python scripts/propose_pictures.py [DOCS_FOLDER]
"""

from __future__ import annotations

import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from envydepth_usd.annotations import load_annotations, parse_annotations  # noqa: E402
from envydepth_usd.errors import EnvyDepthWarning  # noqa: E402
from envydepth_usd.export import export_stage  # noqa: E402
from envydepth_usd.imagefile import draw_text, read_image, write_png  # noqa: E402
from envydepth_usd.pictures import selection_overlay  # noqa: E402
from envydepth_usd.preview import preview_stage  # noqa: E402
from envydepth_usd.probe import probe_from_array, read_probe  # noqa: E402
from envydepth_usd.propose import propose  # noqa: E402
from envydepth_usd.propose.files import camera_height_of  # noqa: E402
from envydepth_usd.resources import sample_annotations  # noqa: E402

CASES = {"courtyard": sample_annotations("courtyard"),
         "interior": ROOT / "benchmarks" / "annotations" / "interior.json"}


def column(ann, probe, folder: Path, stem: str, label: str) -> np.ndarray:
    """Selections above the preview of one document's stage, 512 wide."""
    result = export_stage(ann, folder / f"{stem}.usdc", probe=probe, lights=1024)
    rec = result.recon
    local = np.zeros(rec.owner.shape, dtype=bool)
    for lr in rec.layers:
        local |= lr.local
    sel = np.ascontiguousarray(selection_overlay(rec.radiance, rec.owner, local))
    sel = draw_text(sel, label, 6, 18)
    prev = preview_stage(folder / f"{stem}.usdc", folder / f"{stem}.png", width=254, height=160)
    pic = read_image(prev)[0][..., :3]          # float32 0..1
    pic = np.clip(np.round(pic * 255.0), 0, 255).astype(np.uint8)
    if pic.shape[1] != sel.shape[1]:            # centre the preview under the selections
        pad = sel.shape[1] - pic.shape[1]
        pic = np.pad(pic, ((0, 0), (max(pad, 0) // 2, max(pad, 0) - max(pad, 0) // 2), (0, 0)))
        pic = pic[:, :sel.shape[1]]
    return np.concatenate([sel, pic], axis=0)


def main(argv=None):
    out = Path((argv or sys.argv[1:] or [ROOT / "docs"])[0])
    warnings.simplefilter("ignore", EnvyDepthWarning)
    for name, doc_path in CASES.items():
        hand = load_annotations(doc_path)
        full = np.asarray(read_probe(hand.probe_path()).radiance)
        small = full.reshape(256, full.shape[0] // 256, 512, full.shape[1] // 512, 3).mean(axis=(1, 3))
        probe = probe_from_array(small.astype(np.float32))
        prop = propose(small, camera_height_of(hand), probe=str(hand.probe_path()))
        with tempfile.TemporaryDirectory() as tmp:
            left = column(hand, probe, Path(tmp), "hand", "hand annotation")
            right = column(parse_annotations(prop.document), probe, Path(tmp), "proposal",
                           f"proposal ({prop.scene}, camera height {camera_height_of(hand):g} m)")
        gap = np.full((left.shape[0], 4, 3), 255, np.uint8)
        write_png(out / f"propose_{name}.png", np.concatenate([left, gap, right], axis=1))
        print(f"wrote {out / f'propose_{name}.png'}")


if __name__ == "__main__":
    main()
