"""The original EnvyDepth VPL text format (read by Laval's mitsuba scene builder).

Layout (weberhen/mitsuba_scene_builder
``addVPLS.py`` reads it by splitting lines on single spaces)::

    NVPLS: N
    pos_0: x y z
    nor_0: x y z
    col_0: r g b
    scale_0: s
    pos_1: ...

That reader places a sphere of radius 0.02 at ``pos`` with an ``area``
emitter of radiance ``col`` and ``samplingWeight = scale``; ``nor`` is not
used by it. An isotropic sphere of radius r and radiance L has radiant
intensity ``pi r^2 L`` in every direction, while a VPL emits ``I cos(theta)``.
So we write the radiance that makes the sphere match the VPL *toward the
probe centre* (the spec's "isotropic spheres whose intensity matches the
VPLs toward the probe")::

    col = I cos(theta_c) / (pi r^2),   r = SPHERE_RADIUS = 0.02

with ``theta_c`` between the VPL normal and the direction back to the probe;
``scale`` is 1 (mitsuba's default sampling weight). Away from the centre the
isotropic spheres are wrong where the one-sided lobe matters (behind and
beside the surfaces); this format cannot say more. Coordinates are the
stage's probe frame (Y up, metres).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_write_text
from .errors import InputError

__all__ = ["SPHERE_RADIUS", "format_vpls", "parse_vpls", "write_vpls"]

#: Radius of the spheres the mitsuba scene builder creates (m).
SPHERE_RADIUS = 0.02


def _row(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def format_vpls(positions, normals, intensity, radius: float = SPHERE_RADIUS) -> str:
    """The text of a VPL file for one-sided Lambertian points.

    Parameters
    ----------
    positions, normals : (N, 3) array_like
        Metres; unit normals (emission axes).
    intensity : (N, 3) array_like
        On-axis radiant intensity ``I`` (probe radiance units x m^2).
    radius : float
        Sphere radius the reader uses.
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    I = np.asarray(intensity, dtype=np.float64).reshape(-1, 3)
    d = np.linalg.norm(p, axis=1)
    cos = np.maximum(-np.einsum("ij,ij->i", n, p) / np.maximum(d, 1e-12), 0.0)
    col = I * (cos / (np.pi * radius * radius))[:, None]
    lines = [f"NVPLS: {len(p)}"]
    for i in range(len(p)):
        lines += [f"pos_{i}: {_row(p[i])}", f"nor_{i}: {_row(n[i])}",
                  f"col_{i}: {_row(col[i])}", f"scale_{i}: 1"]
    return "\n".join(lines) + "\n"


def write_vpls(path, positions, normals, intensity, radius: float = SPHERE_RADIUS) -> Path:
    """Write :func:`format_vpls` atomically; returns the path."""
    path = Path(path)
    try:
        atomic_write_text(path, format_vpls(positions, normals, intensity, radius))
    except OSError as e:
        raise InputError(f"cannot write the VPL file ({e.strerror or e})", str(path)) from None
    return path


def parse_vpls(text: str) -> dict:
    """Parse a VPL file: ``{"positions", "normals", "colours", "scales"}`` arrays.

    Raises
    ------
    InputError
        Naming the line that does not fit the format.
    """
    lines = text.splitlines()
    if not lines or not lines[0].startswith("NVPLS: "):
        raise InputError("a VPL file starts with 'NVPLS: N'")
    n = int(lines[0].split(" ")[1])
    if len(lines) != 1 + 4 * n:
        raise InputError(f"NVPLS says {n} lights but there are {len(lines) - 1} lines after it")
    out = {k: np.zeros((n, 3)) for k in ("positions", "normals", "colours")}
    out["scales"] = np.zeros(n)
    for i in range(n):
        for j, (tag, key) in enumerate((("pos", "positions"), ("nor", "normals"),
                                        ("col", "colours"), ("scale", "scales"))):
            k = 1 + 4 * i + j
            parts = lines[k].split(" ")
            if parts[0] != f"{tag}_{i}:":
                raise InputError(f"line {k + 1}: expected '{tag}_{i}:', found {parts[0]!r}")
            vals = [float(v) for v in parts[1:]]
            if key == "scales":
                out[key][i] = vals[0]
            else:
                out[key][i] = vals
    return out
