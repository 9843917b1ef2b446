"""Synthetic probes rendered from known geometry: the independent truth.

A :class:`Room` is a convex room of Lambertian emitters: a floor ``y =
floor_y``, a ceiling ``y = ceiling_y`` and vertical walls along a convex polygon
in the XZ plane that contains the probe. Optional bright rectangles (windows)
sit on the walls and a bright disk (a lamp) on the ceiling. Because every
surface's radiance depends only on the point, not the viewing direction, the
same scene can be rendered as a lat-long probe from any position; so the true
irradiance anywhere in the room is known (:meth:`Room.irradiance`), and so is
the true hit distance of every probe pixel (:meth:`Room.render`).

Open scenes use the same ray caster: walls may end at a roof height and
polygon edges may be open, so :func:`street_canyon` is a street between two
facades under a sky with a :class:`Sun` (a distant disk with a halo), and
:func:`canyon_probe` renders it with masks of the sun's pixels.

Used by the tests, the benchmarks and ``envydepth demo``; pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .latlong import pixel_directions, pixel_solid_angles

__all__ = ["Window", "Sun", "Room", "box_room", "polygon_room", "outdoor_scene", "street_canyon",
           "canyon_probe", "canyon_annotation", "CanyonProbe"]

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
class Sun:
    """A distant disk in the sky along ``direction`` (toward the sun), of
    angular ``diameter_deg`` and uniform ``radiance``, with a soft halo
    (aureole) outside it: ``halo_radiance * exp(-(theta - r) / halo_deg)``
    added to the sky at angle ``theta`` from the centre, ``r`` the disk's
    angular radius."""

    direction: tuple
    diameter_deg: float = 1.0
    radiance: tuple = (4.0e4, 3.7e4, 3.3e4)
    halo_radiance: tuple = (60.0, 55.0, 48.0)
    halo_deg: float = 1.5

    def unit(self) -> np.ndarray:
        """The unit direction toward the sun."""
        d = np.asarray(self.direction, dtype=np.float64)
        return d / np.linalg.norm(d)

    def solid_angle(self) -> float:
        """Solid angle of the disk, ``2 pi (1 - cos r)`` sr."""
        return float(2.0 * np.pi * (1.0 - np.cos(np.radians(0.5 * self.diameter_deg))))

    def irradiance(self) -> np.ndarray:
        """The disk's irradiance at normal incidence (radiance times solid
        angle; the halo not included), ``(3,)``."""
        return np.asarray(self.radiance, dtype=np.float64) * self.solid_angle()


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
    # Open scenes (a street canyon): walls that end at ``wall_top`` (above
    # it, sky), polygon edges with no wall (``open_walls``), a colour per
    # wall, a grid of darker windows on the walls ``(pitch along the wall m,
    # pitch in y m, factor)``, a sky from ``sky_rgb`` at the horizon to
    # ``sky_zenith_rgb`` overhead, and a sun.
    wall_top: float | None = None
    open_walls: tuple = ()
    wall_rgbs: tuple | None = None
    facade_grid: tuple | None = None
    sky_zenith_rgb: tuple | None = None
    sun: Sun | None = None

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
                # The ray leaves the convex prism through the wall it meets
                # first; an open edge or a point above wall_top lets it out
                # (to the ground beyond or the sky).
                t_exit = np.full(d.shape[:-1], np.inf)
                i_exit = np.full(d.shape[:-1], -1, dtype=np.int64)
                for i in range(len(n)):
                    dn = d[..., 0] * n[i, 0] + d[..., 2] * n[i, 1]
                    on = o[..., 0] * n[i, 0] + o[..., 2] * n[i, 1]
                    tw = (off[i] - on) / dn
                    m = (dn > 0) & (tw > 0) & (tw < t_exit)
                    t_exit[m], i_exit[m] = tw[m], i
                solid = i_exit >= 0
                for i in self.open_walls:
                    solid &= i_exit != i
                if self.wall_top is not None:
                    solid &= o[..., 1] + d[..., 1] * np.where(solid, t_exit, 0.0) <= self.wall_top
                m = solid & (t_exit < t)
                t[m], sid[m] = t_exit[m], 2 + i_exit[m]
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
        if self.facade_grid is not None:
            # windows: the middle half of each grid cell, darker
            ps, py, factor = self.facade_grid
            fs = np.mod((x + z) / ps, 1.0)
            fy = np.mod(y / py, 1.0)
            win = (np.abs(fs - 0.5) < 0.25) & (np.abs(fy - 0.5) < 0.25)
            wtex = wtex * np.where(win, factor, 1.0)
        if self.wall_rgbs is None:
            out[walls] = np.asarray(self.wall_rgb) * wtex[walls][:, None]
        else:
            for i, rgb in enumerate(self.wall_rgbs):
                m = sid == 2 + i
                out[m] = np.asarray(rgb) * wtex[m][:, None]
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
            if self.sky_zenith_rgb is None:
                out[sky] = np.asarray(self.sky_rgb) * (0.6 + 0.4 * dy[sky])[:, None]
            else:
                a = np.sqrt(dy[sky])[:, None]
                out[sky] = (1 - a) * np.asarray(self.sky_rgb) + a * np.asarray(self.sky_zenith_rgb)
            if self.sun is not None:
                out[sky] += self._sun_radiance(np.asarray(dirs)[sky])
        return out

    def _sun_radiance(self, dirs):
        """The sun's disk and halo along sky directions ``(N, 3)``."""
        sun = self.sun
        cosang = np.clip(dirs @ sun.unit() / np.linalg.norm(dirs, axis=-1), -1.0, 1.0)
        theta = np.degrees(np.arccos(cosang))
        r = 0.5 * sun.diameter_deg
        halo = np.exp(-np.maximum(theta - r, 0.0) / sun.halo_deg)
        out = halo[:, None] * np.asarray(sun.halo_radiance)
        disk = theta <= r
        out[disk] = np.asarray(sun.radiance)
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


def room_annotation(room: Room, probe: str = "room.exr", window_distance: float | None = None,
                    distant_rest: bool = False) -> dict:
    """An annotation document (format 1) a user would paint on
    :func:`box_room`'s or :func:`polygon_room`'s probe: floor and ceiling as
    horizontal planes at their true heights, the walls extruded from the
    floor, and (for a box room) the window as a vertical plane and the lamp
    as a patch of the ceiling plane. Strokes are placed from the known
    geometry, like an artist's rough strokes: bands through each region's
    middle, and exclude bands on its neighbours. ``distant_rest`` adds a
    last, distant layer ``rest`` (one stroke at the image centre): it keeps
    only what no earlier layer takes."""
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
    if distant_rest:
        layers.append({"name": "rest", "primitive": {"type": "distant"},
                       "strokes": [{"mode": "include", "radius_deg": 2.0,
                                    "points": [[0.5, 0.5]]}]})
    return {"format": "envydepth-annotations", "version": 1, "probe": probe,
            "probe_colorspace": None,
            "selection": {"sigma_r": 0.05, "sigma_s": 0.02, "iterations": 200, "epsilon": 1e-4},
            "layers": layers}


def _sun_direction(azimuth_deg, elevation_deg):
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    return (float(np.cos(e) * np.sin(a)), float(np.sin(e)), float(np.cos(e) * np.cos(a)))


def street_canyon(half_width=3.0, half_length=25.0, ground_y=-1.6, roof_y=9.0,
                  sun_azimuth_deg=4.5, sun_elevation_deg=7.0, sun_diameter_deg=1.0) -> Room:
    """A street running along Z between two facades, open at both ends.

    The ground ``y = ground_y`` extends to the horizon; the facades are the
    planes ``x = +half_width`` (sunlit: bright, with a grid of darker windows)
    and ``x = -half_width`` (in shade), from ``z = -half_length`` to
    ``+half_length`` and up to ``roof_y``; above and beyond them a sky from a
    pale horizon to a blue zenith. The sun, a disk of ``sun_diameter_deg``
    with a soft halo, stands low in the gap at the street's +Z end, at the
    given azimuth (degrees from +Z toward +X) and elevation, a couple of
    degrees from the sunlit facade's end edge in the image (at azimuth
    ``atan(half_width / half_length)``, 6.8 degrees by default).

    The surfaces are emitters of chosen radiance, like every :class:`Room`
    (the sunlit facade's brightness is not derived from the sun); the truth
    away from the probe is :meth:`Room.irradiance` as for the rooms.
    """
    poly = np.array([[-half_width, -half_length], [half_width, -half_length],
                     [half_width, half_length], [-half_width, half_length]])
    # edges: 0 the -Z end (open), 1 x = +half_width, 2 the +Z end (open), 3 x = -half_width
    return Room(floor_y=ground_y, ceiling_y=None, wall_xz=poly, floor_rgb=(0.5, 0.45, 0.38),
                wall_top=roof_y, open_walls=(0, 2),
                wall_rgbs=((0.2, 0.2, 0.2), (3.2, 2.8, 2.2), (0.2, 0.2, 0.2), (0.16, 0.19, 0.26)),
                facade_grid=(2.0, 3.0, 0.55),
                sky_rgb=(1.1, 1.2, 1.35), sky_zenith_rgb=(0.35, 0.55, 1.0),
                sun=Sun(direction=_sun_direction(sun_azimuth_deg, sun_elevation_deg),
                        diameter_deg=sun_diameter_deg))


@dataclass
class CanyonProbe:
    """A rendered :func:`street_canyon` probe: ``radiance (H, W, 3)``, the
    true hit ``distance (H, W)`` (inf for sky), the ``surface`` id per pixel
    (:data:`FLOOR`, ``2 + wall``, :data:`SKY`), the ``sun`` mask (the pixels
    holding part of its disk), the ``halo`` mask (the other sky pixels where
    the halo alone is brighter than the sunlit facade, so that a layer
    spreading from that facade into them climbs) and the ``scene`` (a
    :class:`Room`, for the truth away from the centre)."""

    radiance: np.ndarray
    distance: np.ndarray
    surface: np.ndarray
    sun: np.ndarray
    halo: np.ndarray
    scene: Room


def canyon_probe(height: int = 128, scene: Room | None = None, supersample: int = 4) -> CanyonProbe:
    """Render :func:`street_canyon` (or ``scene``) at ``height x 2 height``
    with ``supersample`` squared rays a pixel; see :class:`CanyonProbe`."""
    scene = scene if scene is not None else street_canyon()
    rad, t, sid = scene.render(height, 2 * height, supersample=supersample)
    sun = scene.sun
    d = pixel_directions(height, 2 * height)
    theta = np.degrees(np.arccos(np.clip(d @ sun.unit(), -1.0, 1.0)))
    r = 0.5 * sun.diameter_deg
    # a pixel holds part of the disk if its centre is within half a pixel's
    # diagonal (0.71 of its pitch) of the rim, and it sees the sky
    visible = sid == SKY
    disk = visible & (theta <= r + 0.75 * 180.0 / height)
    facade = max(float(np.mean(c)) for c in scene.wall_rgbs)
    halo = np.mean(sun.halo_radiance) * np.exp(-np.maximum(theta - r, 0.0) / sun.halo_deg)
    return CanyonProbe(rad, t, sid, disk, visible & ~disk & (halo >= facade), scene)


def canyon_annotation(probe: str = "canyon.exr", ground_y: float = -1.6, half_width: float = 3.0) -> dict:
    """The annotation (format 1) an artist paints on :func:`street_canyon`:
    the ground, the sunlit facade, the facade in shade, each a plane, and the
    sky; include strokes through each region and exclude strokes on its
    neighbours. No stroke touches the sun or its halo."""
    def stroke(mode, pts, radius=2.0):
        return {"mode": mode, "radius_deg": radius, "points": [[round(u, 4), round(v, 4)] for u, v in pts]}

    def vline(u, v0, v1, n=7):
        return [(u, float(v)) for v in np.linspace(v0, v1, n)]

    ground = _line(0.82)
    sky_top = _line(0.05)
    # +X facade around u = 0.25, -X facade around u = 0.75; from ~30 degrees
    # below to ~50 above the horizon at their nearest
    sunlit = vline(0.22, 0.25, 0.6) + vline(0.28, 0.25, 0.6)
    shaded = vline(0.72, 0.25, 0.6) + vline(0.78, 0.25, 0.6)
    layers = [
        {"name": "ground", "primitive": {"type": "horizontal_plane", "height": ground_y},
         "strokes": [stroke("include", ground, 3.0), stroke("exclude", _line(0.4), 3.0)]},
        {"name": "sunlit facade", "primitive": {"type": "vertical_plane", "distance": half_width},
         "strokes": [stroke("include", sunlit[:7]), stroke("include", sunlit[7:]),
                     stroke("exclude", ground, 3.0), stroke("exclude", sky_top, 3.0)]},
        {"name": "shaded facade", "primitive": {"type": "vertical_plane", "distance": half_width},
         "strokes": [stroke("include", shaded[:7]), stroke("include", shaded[7:]),
                     stroke("exclude", ground, 3.0), stroke("exclude", sky_top, 3.0)]},
        {"name": "sky", "primitive": {"type": "distant"},
         "strokes": [stroke("include", sky_top, 3.0),
                     stroke("include", vline(0.02, 0.4, 0.48, 3)),
                     stroke("include", vline(0.98, 0.4, 0.48, 3))]},
    ]
    return {"format": "envydepth-annotations", "version": 1, "probe": probe,
            "probe_colorspace": None,
            "selection": {"sigma_r": 0.05, "sigma_s": 0.02, "iterations": 200, "epsilon": 1e-4},
            "layers": layers}
