"""Synthetic probes rendered from known geometry: the independent truth.

A :class:`Room` is a convex room of Lambertian emitters: a floor ``y =
floor_y``, a ceiling ``y = ceiling_y`` and vertical walls along a convex polygon
in the XZ plane that contains the probe. Optional bright rectangles (windows)
sit on the walls and a bright disk (a lamp) on the ceiling. Because every
surface's radiance depends only on the point, not the viewing direction, the
same scene can be rendered as a lat-long probe from any position; so the true
irradiance anywhere in the room is known (:meth:`Room.irradiance`), and so is
the true hit distance of every probe pixel (:meth:`Room.render`).

Used by the tests, the benchmarks and ``envydepth demo``; pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .latlong import pixel_directions, pixel_solid_angles

__all__ = ["Window", "Room", "box_room", "polygon_room", "outdoor_scene"]

FLOOR, CEILING = 0, 1          # surface ids; walls are 2 + wall index
SKY = -1


@dataclass
class Window:
    """A bright rectangle on wall ``wall`` (index into the polygon's edges),
    centred at fraction ``centre`` along the edge, ``width`` m wide, from
    ``bottom`` to ``top`` m in y."""

    wall: int
    centre: float = 0.5
    width: float = 1.2
    bottom: float = -0.3
    top: float = 0.9
    radiance: tuple = (30.0, 28.0, 25.0)


@dataclass
class Room:
    floor_y: float
    ceiling_y: float | None
    wall_xz: np.ndarray                    # (M, 2) convex polygon, counter-clockwise seen from +Y
    floor_rgb: tuple = (0.25, 0.16, 0.09)
    ceiling_rgb: tuple = (0.78, 0.78, 0.84)      # brighter than the walls, as painted ceilings are
    wall_rgb: tuple = (0.45, 0.42, 0.36)
    windows: list = field(default_factory=list)
    lamp: tuple | None = None              # (x, z, radius, (r, g, b)) on the ceiling
    sky_rgb: tuple = (1.0, 1.2, 1.6)       # for rooms without ceiling / walls (outdoor)

    # --- geometry --------------------------------------------------------
    def _walls(self):
        p = np.asarray(self.wall_xz, dtype=np.float64)
        a, b = p, np.roll(p, -1, axis=0)
        e = b - a
        # outward normal of a counter-clockwise polygon (XZ with x right, z
        # down the page when seen from +Y) is (e_z, -e_x) up to orientation;
        # fix the orientation with the polygon's centroid.
        n = np.stack([e[:, 1], -e[:, 0]], axis=1)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        c = p.mean(axis=0)
        flip = ((a - c) * n).sum(1) < 0
        n[flip] *= -1
        off = (a * n).sum(1)
        return a, b, n, off

    def trace(self, origins, dirs):
        """First hit of rays: distance t (inf for sky), surface id, points."""
        o = np.broadcast_to(np.asarray(origins, dtype=np.float64), np.shape(dirs))
        d = np.asarray(dirs, dtype=np.float64)
        t = np.full(d.shape[:-1], np.inf)
        sid = np.full(d.shape[:-1], SKY, dtype=np.int64)
        with np.errstate(divide="ignore", invalid="ignore"):
            tf = (self.floor_y - o[..., 1]) / d[..., 1]
            m = (d[..., 1] < 0) & (tf > 0) & (tf < t)
            t[m], sid[m] = tf[m], FLOOR
            if self.ceiling_y is not None:
                tc = (self.ceiling_y - o[..., 1]) / d[..., 1]
                m = (d[..., 1] > 0) & (tc > 0) & (tc < t)
                t[m], sid[m] = tc[m], CEILING
            if len(self.wall_xz):
                _, _, n, off = self._walls()
                for i in range(len(n)):
                    dn = d[..., 0] * n[i, 0] + d[..., 2] * n[i, 1]
                    on = o[..., 0] * n[i, 0] + o[..., 2] * n[i, 1]
                    tw = (off[i] - on) / dn
                    m = (dn > 0) & (tw > 0) & (tw < t)
                    t[m], sid[m] = tw[m], 2 + i
        pts = o + d * np.where(np.isfinite(t), t, 0.0)[..., None]
        return t, sid, pts

    def radiance_at(self, pts, sid, dirs):
        """Radiance of the surface points (or of the sky along ``dirs``)."""
        out = np.zeros(pts.shape[:-1] + (3,))
        x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
        # Smooth, mild texture: real surfaces are not flat colour, but the
        # variation stays well inside one layer's range bandwidth.
        tex = 1.0 + 0.08 * np.sin(1.7 * x + 0.4) * np.cos(1.3 * z - 0.2)
        m = sid == FLOOR
        out[m] = np.asarray(self.floor_rgb) * tex[m][:, None]
        m = sid == CEILING
        out[m] = np.asarray(self.ceiling_rgb) * tex[m][:, None]
        if self.lamp is not None and self.ceiling_y is not None:
            lx, lz, lr, lrgb = self.lamp
            lm = m & ((x - lx) ** 2 + (z - lz) ** 2 <= lr * lr)
            out[lm] = np.asarray(lrgb)
        walls = sid >= 2
        wtex = 1.0 + 0.06 * np.sin(2.1 * y + 0.9 * (x + z))
        out[walls] = np.asarray(self.wall_rgb) * wtex[walls][:, None]
        if self.windows:
            a, b, _, _ = self._walls()
            for win in self.windows:
                i = win.wall
                e = b[i] - a[i]
                el = np.linalg.norm(e)
                s = ((x - a[i, 0]) * e[0] + (z - a[i, 1]) * e[1]) / el
                cs = win.centre * el
                wm = (sid == 2 + i) & (np.abs(s - cs) <= win.width / 2) & \
                     (y >= win.bottom) & (y <= win.top)
                out[wm] = np.asarray(win.radiance)
        sky = sid == SKY
        if sky.any():
            dy = np.clip(np.asarray(dirs)[..., 1], 0.0, 1.0)
            out[sky] = np.asarray(self.sky_rgb) * (0.6 + 0.4 * dy[sky])[:, None]
        return out

    # --- rendering -------------------------------------------------------
    def render(self, height: int, width: int, origin=(0.0, 0.0, 0.0), supersample: int = 1):
        """Lat-long probe at ``origin``: radiance ``(H, W, 3)`` float32, hit
        distance ``(H, W)`` (inf for sky) and surface id ``(H, W)`` at pixel
        centres. ``supersample`` averages s x s sub-pixel rays for the
        radiance (anti-aliased edges, as a camera would record)."""
        d = pixel_directions(height, width)
        t, sid, pts = self.trace(np.asarray(origin, dtype=np.float64), d)
        if supersample <= 1:
            rad = self.radiance_at(pts, sid, d)
        else:
            hs, ws = height * supersample, width * supersample
            ds = pixel_directions(hs, ws)
            _, sids, ptss = self.trace(np.asarray(origin, dtype=np.float64), ds)
            r = self.radiance_at(ptss, sids, ds)
            # Sub-pixel rows differ in solid angle; weight them exactly.
            wts = pixel_solid_angles(hs, ws)[..., None]
            r = (r * wts).reshape(height, supersample, width, supersample, 3).sum((1, 3))
            rad = r / wts.reshape(height, supersample, width, supersample, 1).sum((1, 3))
        return rad.astype(np.float32), t, sid

    def irradiance(self, point, normals, height: int = 512):
        """True irradiance at ``point`` for each receiver normal, from a
        lat-long rendered there: ``sum L dOmega max(0, w . n)``."""
        w = 2 * height
        rad, _, _ = self.render(height, w, origin=point, supersample=2)
        d = pixel_directions(height, w).reshape(-1, 3)
        Lw = rad.reshape(-1, 3).astype(np.float64) * pixel_solid_angles(height, w).reshape(-1, 1)
        n = np.atleast_2d(np.asarray(normals, dtype=np.float64))
        return np.maximum(n @ d.T, 0.0) @ Lw


def box_room(half_x=2.5, half_z=3.0, floor_y=-1.5, ceiling_y=1.3, window=True, lamp=True) -> Room:
    """A rectangular room around the probe with a window on the +Z wall,
    centred on the Z axis, and a ceiling lamp."""
    poly = np.array([[-half_x, -half_z], [half_x, -half_z], [half_x, half_z], [-half_x, half_z]])
    wins = [Window(wall=2, centre=0.5, width=1.6, bottom=-0.4, top=0.9)] if window else []
    return Room(floor_y=floor_y, ceiling_y=ceiling_y, wall_xz=poly, windows=wins,
                lamp=(0.6, -0.8, 0.25, (60.0, 55.0, 45.0)) if lamp else None)


def polygon_room(floor_y=-1.4, ceiling_y=1.4) -> Room:
    """A non-rectangular (pentagonal, irregular) convex room."""
    poly = np.array([[-2.2, -1.8], [1.5, -2.6], [3.1, 0.4], [1.2, 2.4], [-2.6, 1.6]])
    return Room(floor_y=floor_y, ceiling_y=ceiling_y, wall_xz=poly)


def outdoor_scene(ground_y=-1.7) -> Room:
    """Ground plane under an open sky (no walls, no ceiling)."""
    return Room(floor_y=ground_y, ceiling_y=None, wall_xz=np.zeros((0, 2)),
                floor_rgb=(0.2, 0.18, 0.15))


def _line(v, u0=0.02, u1=0.98, n=9):
    return [[round(float(u), 4), round(float(v), 4)] for u in np.linspace(u0, u1, n)]


def room_annotation(room: Room, probe: str = "room.exr", window_distance: float | None = None) -> dict:
    """An annotation document (format 1) a user would paint on
    :func:`box_room`'s or :func:`polygon_room`'s probe: floor and ceiling as
    horizontal planes at their true heights, the walls extruded from the
    floor, and (for a box room) the window as a vertical plane and the lamp
    as a patch of the ceiling plane. Strokes are placed from the known
    geometry, like an artist's rough strokes: bands through each region's
    middle, and exclude bands on its neighbours."""
    from .latlong import direction_to_uv

    layers = []
    if room.windows and window_distance is not None:
        win = room.windows[0]
        a, b, _, _ = room._walls()
        p = a[win.wall] + win.centre * (b[win.wall] - a[win.wall])
        u, v = direction_to_uv(np.array([p[0], 0.5 * (win.bottom + win.top), p[1]]))
        layers.append({"name": "window", "primitive": {"type": "vertical_plane", "distance": window_distance},
                       "strokes": [{"mode": "include", "radius_deg": 2.0,
                                    "points": [[round(float(u) - 0.01, 4), round(float(v), 4)],
                                               [round(float(u) + 0.01, 4), round(float(v), 4)]]}]})
    if room.lamp is not None:
        lx, lz, _, _ = room.lamp
        u, v = direction_to_uv(np.array([lx, room.ceiling_y, lz]))
        layers.append({"name": "lamp", "primitive": {"type": "horizontal_plane", "height": room.ceiling_y},
                       "strokes": [{"mode": "include", "radius_deg": 1.0,
                                    "points": [[round(float(u), 4), round(float(v), 4)]]}]})
    floor_v, ceil_v, wall_v = 0.85, 0.15, 0.5
    layers.append({"name": "floor", "primitive": {"type": "horizontal_plane", "height": room.floor_y},
                   "strokes": [{"mode": "include", "radius_deg": 3.0, "points": _line(floor_v)},
                               {"mode": "exclude", "radius_deg": 3.0, "points": _line(wall_v)}]})
    if room.ceiling_y is not None:
        strokes = [{"mode": "include", "radius_deg": 3.0, "points": _line(ceil_v)},
                   {"mode": "exclude", "radius_deg": 3.0, "points": _line(wall_v)}]
        if room.windows:
            # The strip of wall above the window is walled off from the
            # exclude band by the window itself: exclude it explicitly.
            strokes.append({"mode": "exclude", "radius_deg": 1.0, "points": _line(0.39, 0.465, 0.535, 5)})
        layers.append({"name": "ceiling", "primitive": {"type": "horizontal_plane", "height": room.ceiling_y},
                       "strokes": strokes})
    if len(room.wall_xz):
        wall_strokes = [{"mode": "include", "radius_deg": 3.0, "points": _line(wall_v, 0.02, 0.98, 17)}]
        if room.windows:
            # Around the window, not across it: above and below, and the sides.
            wall_strokes = [{"mode": "include", "radius_deg": 3.0, "points": _line(wall_v, 0.02, 0.43, 7)},
                            {"mode": "include", "radius_deg": 3.0, "points": _line(wall_v, 0.57, 0.98, 7)},
                            {"mode": "include", "radius_deg": 1.0, "points": _line(0.39, 0.465, 0.535, 5)},
                            {"mode": "include", "radius_deg": 1.5, "points": _line(0.60, 0.40, 0.60, 7)}]
        wall_strokes += [{"mode": "exclude", "radius_deg": 3.0, "points": _line(floor_v)},
                         {"mode": "exclude", "radius_deg": 3.0, "points": _line(ceil_v)}]
        layers.append({"name": "walls", "primitive": {"type": "extrusion", "reference": "floor"},
                       "strokes": wall_strokes})
    else:
        layers.append({"name": "sky", "primitive": {"type": "distant"},
                       "strokes": [{"mode": "include", "radius_deg": 3.0, "points": _line(0.2)}]})
    return {"format": "envydepth-annotations", "version": 1, "probe": probe,
            "probe_colorspace": None,
            "selection": {"sigma_r": 0.05, "sigma_s": 0.02, "iterations": 200, "epsilon": 1e-4},
            "layers": layers}
