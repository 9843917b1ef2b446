"""How much memory an extraction needs, estimated before it starts.

A run that cannot fit should be refused in a second with a message, not
killed (or fail with a ``MemoryError``) after minutes. :func:`estimate_bytes`
is a linear model of the peak resident memory of ``envydepth extract``,
fitted to measured runs (``benchmarks/bench_scale.py`` prints the estimate
beside the measured peak): a fixed part (the interpreter, numpy, numba, USD,
OpenImageIO), a part per probe pixel (the probe, its directions and solid
angles, the residual, the VPL arrays and the stage's copy of them, which are
bounded by the pixel count), a part per pixel and layer (the seeds,
selections and masks), and a part for the selection's work grid, which
grows faster than its node count (small on the default grid, gigabytes when
a tiny ``sigma_s`` or a large ``--work-height`` makes the grid as fine as a
large probe).
:func:`available_bytes` reads what the system can give (``MemAvailable`` of
``/proc/meminfo``, lowered by a cgroup limit or an address-space rlimit).
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import InputError

__all__ = ["BASE_BYTES", "PIXEL_BYTES", "LAYER_PIXEL_BYTES", "NODE_BYTES", "NODE_EXPONENT",
           "estimate_bytes", "run_estimate", "available_bytes", "probe_shape", "check_memory",
           "memory_message"]

#: Fixed part: the interpreter and the libraries loaded (bytes).
BASE_BYTES = 600e6
#: Per probe pixel, whatever the layers (bytes): with the emissive
#: representation's textures and meshes, computed beside the stage's authoring.
PIXEL_BYTES = 230.0
#: Per probe pixel and layer (bytes).
LAYER_PIXEL_BYTES = 20.0
#: The selection's work grid: ``NODE_BYTES * nodes ** NODE_EXPONENT``. An
#: empirical fit (not a count of arrays): 0.27 GB for 89k nodes, 0.43 GB for
#: 131k, 3.85 GB for 524k (benchmarks/bench_scale.py --sigma-s); negligible
#: on the default grid (48 x 96 nodes for the default sigma_s).
NODE_BYTES = 3.98
NODE_EXPONENT = 1.57


def estimate_bytes(height: int, width: int, layers: int, work_nodes: int = 0) -> float:
    """The estimated peak resident memory of an extraction (bytes).

    Parameters
    ----------
    height, width : int
        The probe's size in pixels.
    layers : int
        Layers of the document.
    work_nodes : int
        Nodes of the selection's work grid (0 for the exact engine, whose
        probes are small).
    """
    px = float(height) * float(width)
    return (BASE_BYTES + PIXEL_BYTES * px + LAYER_PIXEL_BYTES * px * max(layers, 1)
            + NODE_BYTES * float(work_nodes) ** NODE_EXPONENT)


def _meminfo_available() -> float | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    return None


def _cgroup_room() -> float | None:
    """What the cgroup (v2 or v1) memory limit leaves, if there is one."""
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            limit = Path(limit_file).read_text().strip()
            usage = float(Path(usage_file).read_text().strip())
        except (OSError, ValueError):
            continue
        if limit == "max":
            return None
        try:
            lim = float(limit)
        except ValueError:
            return None
        if lim >= 2 ** 60:          # v1's "no limit"
            return None
        return max(lim - usage, 0.0)
    return None


def _rlimit_room() -> float | None:
    try:
        import resource
        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError):
        return None
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            vsize = float(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        vsize = 0.0
    return max(float(soft) - vsize, 0.0)


def _rss_now() -> float:
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            return float(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0.0


def available_bytes() -> float | None:
    """Memory this process can still get (bytes), or None if unknown: the
    smallest of the system's available memory, the cgroup's room and the
    address-space limit's room. ``ENVYDEPTH_MEMORY_LIMIT`` (bytes, or with a
    ``G``/``M`` suffix) lowers it further, e.g. to share a machine."""
    values = [v for v in (_meminfo_available(), _cgroup_room(), _rlimit_room()) if v is not None]
    env = os.environ.get("ENVYDEPTH_MEMORY_LIMIT", "").strip()
    if env:
        scale = {"G": 1e9, "M": 1e6, "K": 1e3}.get(env[-1].upper(), 1.0)
        try:
            values.append(float(env[:-1] if scale != 1.0 else env) * scale)
        except ValueError:
            raise InputError(f"expected a number of bytes (or 6G, 500M), found {env!r}",
                             "ENVYDEPTH_MEMORY_LIMIT") from None
    return min(values) if values else None


def probe_shape(annotations, probe=None) -> tuple[int, int] | None:
    """``(H, W)`` of the probe without reading its pixels (its header), or
    None when the file cannot be read (the probe reader reports why)."""
    if probe is not None:
        h, w = probe.radiance.shape[:2]
        return int(h), int(w)
    from .imagefile import image_size
    try:
        return image_size(annotations.probe_path())
    except InputError:
        return None


def _work_nodes(h: int, w: int, annotations, engine: str, work_height) -> int:
    """Nodes of the selection's work grid."""
    from . import selection
    if engine == "exact":
        return 0                 # bounded by EXACT_MAX_PIXELS: small
    sigma_s = annotations.selection.resolved()["sigma_s"]
    hc, wc = selection.work_shape(h, w, sigma_s, work_height)
    return hc * wc


def run_estimate(annotations, probe=None, engine="fine", work_height=None) -> float | None:
    """The peak bytes an extraction of ``annotations`` needs (None when the
    probe's size cannot be read without loading it)."""
    shape = probe_shape(annotations, probe)
    if shape is None:
        return None
    h, w = shape
    return estimate_bytes(h, w, len(annotations.layers),
                          _work_nodes(h, w, annotations, engine, work_height))


def _gb(n: float) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e9 else f"{n / 1e6:.0f} MB"


def memory_message(annotations, probe=None, engine="fine", work_height=None,
                   available=None) -> str:
    """``needs about N GB; M available; use a smaller probe or --work-height``."""
    need = run_estimate(annotations, probe, engine, work_height)
    avail = available_bytes() if available is None else available
    shape = probe_shape(annotations, probe)
    size = f"a {shape[1]}x{shape[0]} probe with {len(annotations.layers)} layers " \
        if shape else ""
    need_s = f"needs about {_gb(need)}" if need is not None else "ran out of memory"
    avail_s = f"; {_gb(avail)} available" if avail is not None else ""
    return (f"{size}{need_s}{avail_s}; use a smaller probe or --work-height "
            "(a coarser selection grid)").lstrip()


def check_memory(annotations, probe=None, engine="fine", work_height=None) -> None:
    """An InputError, before any work, when the run's estimated peak memory
    exceeds what is available (see the module docstring)."""
    need = run_estimate(annotations, probe, engine, work_height)
    avail = available_bytes()
    # The fixed part is (mostly) resident already; what must still be found
    # is the rest.
    if need is None or avail is None or need - min(_rss_now(), BASE_BYTES) <= avail:
        return
    where = str(annotations.probe_path())
    raise InputError(memory_message(annotations, probe, engine, work_height, avail), where)
