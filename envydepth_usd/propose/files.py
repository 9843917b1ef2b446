"""``envydepth propose``'s file work: read the probe, propose, write the
document atomically, and the one-line summary."""

from __future__ import annotations

import os
from pathlib import Path

from ..annotations import parse_annotations, save_annotations
from ..atomic import check_writable
from ..errors import InputError
from .layout import Proposal, propose

__all__ = ["default_output", "propose_file", "propose_sample", "camera_height_of", "summary"]


def default_output(probe) -> Path:
    """``<probe stem>_proposal.json`` in the current folder."""
    return Path(f"{Path(probe).stem}_proposal.json")


def _probe_field(probe: Path, output: Path) -> str:
    """The probe's path as the document names it: relative to the
    document's folder where it can be, else absolute."""
    folder = output.resolve().parent
    try:
        return Path(os.path.relpath(probe.resolve(), folder)).as_posix()
    except ValueError:          # another drive (Windows)
        return str(probe.resolve())


def propose_file(probe, output, camera_height: float, scene: str | None = None) -> Proposal:
    """Propose a document for the probe file and write it to ``output``.

    Raises
    ------
    InputError
        If the output is the probe, cannot be written, or the probe is not
        a readable probe.
    """
    from ..export import same_file
    from ..probe import read_probe

    probe, output = Path(probe), Path(output)
    if probe.exists() and same_file(output, probe):
        raise InputError("the output is the probe; writing it would destroy it; choose another "
                         "output path", str(output))
    if output.suffix.lower() != ".json":
        raise InputError("the proposal is an annotation document; give an output ending in .json",
                         str(output))
    check_writable(output)
    p = read_probe(probe)
    prop = propose(p.radiance, camera_height, scene=scene, probe=_probe_field(probe, output))
    save_annotations(parse_annotations(prop.document, source=str(output)), output)
    return prop


def camera_height_of(annotations) -> float:
    """The camera height a hand-made document implies: minus the height of
    its first floor (a ``horizontal_plane`` below the probe)."""
    for lay in annotations.layers:
        p = lay.primitive
        if p.type == "horizontal_plane" and p.params["height"] < 0:
            return -float(p.params["height"])
    raise InputError("the document has no floor or ground (a horizontal_plane below the probe) "
                     "to take the camera height from", str(annotations.source))


def propose_sample(annotations_path, folder, stem: str) -> tuple[Path, Proposal]:
    """``envydepth demo --propose``: the proposal for a bundled sample's
    probe, with the camera height of its hand annotation, written as
    ``folder/<stem>.json``."""
    from ..annotations import load_annotations
    hand = load_annotations(annotations_path)
    out = Path(folder) / f"{stem}.json"
    return out, propose_file(hand.probe_path(), out, camera_height_of(hand))


def summary(prop: Proposal, output, seconds: float) -> str:
    """One line: the scene, each layer's primitive, the stroke count."""
    parts = []
    for lay in prop.document["layers"]:
        pr = lay["primitive"]
        if pr["type"] == "horizontal_plane":
            what = f"plane at {pr['height']:+.2f} m"
        elif pr["type"] == "extrusion":
            what = f"extrusion on {pr['reference']}"
        else:
            what = pr["type"]
        parts.append(f"{lay['name']} ({what}, {len(lay['strokes'])} strokes)")
    return (f"proposed {prop.scene} (sky above 30 deg: {100 * prop.sky_share:.1f}% of the sphere): "
            + ", ".join(parts) + f" -> {output} ({seconds:.1f} s)")
