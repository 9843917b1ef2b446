"""A small CPU preview renderer: test objects near the probe centre under
plain IBL and under the reconstructed local lighting.

Pure numpy, vectorised over pixels x lights. It ray-casts a pinhole camera
into a scene of test spheres and a ground shadow catcher and shades each
hit with direct light only:

* a *dome* (a lat-long radiance map, the original probe or the distant
  residual), turned into directional samples: ``samples=None`` uses every
  pixel (``L dOmega``, exact quadrature), an integer draws that many
  directions by importance sampling (probability proportional to the
  pixel's luminance times its solid angle, stratified and deterministic),
  each weighted ``L dOmega / p``;
* *point lights* (:class:`~envydepth_usd.lights.LightSet`: VPLs or cluster
  lights) with a cosine lobe (one-sided Lambertian, the stage's model) or
  isotropic;
* *distant sources* (:class:`~envydepth_usd.reconstruction.DistantSource`,
  the stage's DistantLights: the sun), each a uniform disk of its angular
  diameter seen from every point alike: ``sun_samples`` stratified,
  deterministic directions over the disk (a sunflower pattern, equal solid
  angle each), each carrying ``irradiance / sun_samples``. One sample is the
  disk's centre: ``E = irradiance max(0, n . d)`` exactly; more give the
  penumbra.

* the *emissive representation* (``Lighting.proxies``, :mod:`.proxy_light`):
  textured proxy meshes that light and occlude, the filled dome past them,
  the distant sources shadowed by them.

Each light and dome sample is tested for occlusion by the test spheres
(shadow rays); the lights representation's proxy geometry is not an
occluder, the emissive representation's is. Materials: Lambertian albedo
plus an optional normalised Blinn-Phong lobe ``rho_s (m + 8) / (8 pi) (n .
h)^m``, and a reflection lobe (``mirror``, ``gloss``: :func:`reflection`),
which traces what the environment shows along reflected rays: a mirror sees
the room in the emissive representation, black holes in the lights' residual.
The ground is a shadow catcher: it shows the background (the probe seen
through it) times the ratio of its shadowed to unshadowed irradiance, so only
the test objects' shadows appear.

Radiometry: a receiver with normal n gets ``E = sum_k I_k lobe_k |v|^-2 max(0,
n . v^)`` from point lights and ``sum_s w_s max(0, n . w_s)`` from a dome or
a distant source's samples; a Lambertian surface of albedo rho reflects
``rho E / pi``. A distant source's samples and a dome's are the same kind of
light (a direction and a weight, shadow rays without end), so they are
traced together.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .latlong import direction_to_uv
from .light_samples import disk_samples, distant_samples, dome_samples
from .lights import LightSet
from .vpl import lobe_emission

__all__ = ["TestSphere", "Scene", "Lighting", "Camera", "dome_samples", "disk_samples",
           "distant_samples", "irradiance", "lobe_directions", "reflection",
           "shade", "render", "default_scene", "default_camera", "camera_rays", "intersect_scene"]


@dataclass(frozen=True)
class TestSphere:
    """A test object: sphere, Lambertian albedo, optional glossy lobe."""

    centre: tuple
    radius: float
    albedo: tuple = (0.8, 0.8, 0.8)
    specular: float = 0.0
    exponent: float = 64.0
    mirror: float = 0.0        # reflectance of a reflection lobe (0: none)
    gloss: float = 0.0         # its Phong exponent; 0: a perfect mirror (one ray)


@dataclass
class Scene:
    """Test spheres and an optional ground shadow catcher at ``y = ground``."""

    spheres: list = field(default_factory=list)
    ground: float | None = None
    ground_radius: float = 3.0


@dataclass
class Lighting:
    """What lights the scene.

    Attributes
    ----------
    dome : (H, W, 3) ndarray or None
        Lat-long radiance (USD DomeLight convention, latlong.py).
    samples : int or None
        Dome samples (None: every pixel, exact).
    lights : LightSet or None
        Point lights.
    lobe : {"cosine", "hemisphere", "isotropic"}
        Emission of the point lights: ``I cos theta`` in front (the stage's
        model), ``I`` in front and nothing behind (a SphereLight whose shaping
        focus is dropped, e.g. by Blender's importer), or ``I`` everywhere.
    suns : sequence of DistantSource
        Distant sources (direction, angular diameter, irradiance at normal
        incidence), e.g. a stage's DistantLights.
    sun_samples : int
        Directions per distant source over its disk (1: its centre only, a
        hard shadow).
    proxies : ProxyScene, optional
        The emissive representation (:mod:`.proxy_light`): its textured
        surfaces light and occlude, its filled dome lights past them, the
        suns are shadowed by them; ``dome``, ``samples`` and ``lights`` are
        then not used (``proxy_samples`` directions and ``proxy_emitters``
        emitter samples, :func:`.proxy_light.sampled_irradiance`).
    environment : (H, W, 3) ndarray, optional
        What reflections see at infinity (default ``dome``; with ``proxies``,
        what a reflected ray that meets no proxy sees, default their dome).
    """

    dome: np.ndarray | None = None
    samples: int | None = 1024
    lights: LightSet | None = None
    lobe: str = "cosine"
    suns: tuple = ()
    sun_samples: int = 16
    proxies: object = None
    environment: np.ndarray | None = None
    proxy_samples: int = 512
    proxy_emitters: int = 512


@dataclass(frozen=True)
class Camera:
    eye: tuple
    target: tuple
    fov_deg: float = 55.0


def _blocked(b, c2, tmax, skip, i):
    """Sphere ``i`` blocks a ray whose closest approach parameter is ``b``
    (distance along the ray to the foot of the centre) and ``c2 = |oc|^2 -
    R^2``: in front, nearer than R, and before ``tmax``."""
    hit = (b > 0) & (b * b > c2)
    if tmax is not None:
        hit &= (b - np.sqrt(np.maximum(b * b - c2, 0))) < tmax
    if skip is not None:
        hit &= (skip != i)[:, None]
    return hit


def irradiance(points, normals, lighting: Lighting, spheres=(), *, views=None,
               exponent=None, skip=None, chunk: int = 2048):
    """Direct irradiance (and optionally a Blinn-Phong lobe) at receivers.

    Parameters
    ----------
    points, normals : (P, 3) ndarray
    lighting : Lighting
    spheres : sequence of TestSphere
        Occluders. A receiver's own sphere (``skip``: its index, per point
        or scalar) is not tested: on a convex surface ``n . l > 0`` already
        excludes it.
    views : (P, 3) ndarray, optional
        Unit directions from the points to the eye; with ``exponent`` the
        glossy integral ``sum (n . h)^m (n . l) L`` is returned too.

    Returns
    -------
    E : (P, 3) ndarray
        Shadowed irradiance.
    E_open : (P, 3) ndarray
        Unshadowed irradiance.
    G : (P, 3) ndarray or None
        Shadowed glossy integral (when ``views`` is given).

    Notes
    -----
    Every pairwise quantity comes from matrix products: with ``v = y - x``,
    ``|v|^2 = |x|^2 + |y|^2 - 2 x.y``, ``n.v = n.y - n.x``, and a sphere of
    centre c blocks the segment when its foot ``b = (c - x).v / |v|`` lies
    in front within R. Pairs are float32, sums float64.
    """
    if lighting.proxies is not None:
        from .proxy_light import sampled_irradiance
        sc = lighting.proxies
        E, E0 = sampled_irradiance(sc, sc.probe, points, normals, spheres=spheres, skip=skip,
                                   suns=lighting.suns, sun_samples=lighting.sun_samples,
                                   samples=lighting.proxy_samples, emitters=lighting.proxy_emitters)
        return E, E0, (np.zeros_like(E) if views is not None and exponent is not None else None)
    f32 = np.float32
    x = np.asarray(points, dtype=f32).reshape(-1, 3)
    n = np.asarray(normals, dtype=f32).reshape(-1, 3)
    P = len(x)
    gloss = views is not None and exponent is not None
    if gloss:
        views = np.asarray(views, dtype=f32).reshape(-1, 3)
    skip = None if skip is None else np.broadcast_to(np.asarray(skip), (P,))
    centres = np.array([s.centre for s in spheres], dtype=f32).reshape(-1, 3)
    radii = np.array([s.radius for s in spheres], dtype=f32)
    E = np.zeros((P, 3))
    E0 = np.zeros((P, 3))
    G = np.zeros((P, 3)) if gloss else None
    dome = None
    if lighting.dome is not None or len(lighting.suns):
        # the dome's samples and the distant sources' are traced alike
        dirs, wts = distant_samples(lighting.suns, lighting.sun_samples)
        if lighting.dome is not None:
            dd, dwt = dome_samples(lighting.dome, lighting.samples)
            dirs, wts = np.concatenate([dd, dirs]), np.concatenate([dwt, wts])
        dome = (dirs.astype(f32), wts)
    pts = None
    if lighting.lights is not None and len(lighting.lights):
        ls = lighting.lights
        pts = (ls.positions.astype(f32), ls.axes.astype(f32), ls.intensity)
    K = 512
    for s0 in range(0, P, chunk):
        sl = slice(s0, s0 + chunk)
        xs, ns = x[sl], n[sl]
        sk = None if skip is None else skip[sl]
        oc = centres[None, :, :] - xs[:, None, :]                      # (p, S, 3)
        c2 = (oc * oc).sum(-1) - radii[None] ** 2                      # (p, S)
        if gloss:
            m = f32(exponent)
            vs = views[sl]
            nv = (ns * vs).sum(1)[:, None]
        if dome is not None:
            for k0 in range(0, len(dome[0]), K):
                dk, wk = dome[0][k0:k0 + K], dome[1][k0:k0 + K]
                cos = np.maximum(ns @ dk.T, 0)
                vis = np.ones(cos.shape, dtype=bool)
                for i in range(len(spheres)):
                    vis &= ~_blocked(oc[:, i] @ dk.T, c2[:, i, None], None, sk, i)
                E[sl] += (cos * vis) @ wk
                E0[sl] += cos @ wk
                if gloss:
                    nh = (ns @ dk.T + nv) / np.sqrt(np.maximum(2 + 2 * (vs @ dk.T), 1e-12))
                    G[sl] += (np.clip(nh, 0, 1) ** m * cos * vis) @ wk
        if pts is not None:
            xx = (xs * xs).sum(1)[:, None]
            nx = (ns * xs).sum(1)[:, None]
            for k0 in range(0, len(pts[0]), K):
                y, a, Ik = pts[0][k0:k0 + K], pts[1][k0:k0 + K], pts[2][k0:k0 + K]
                xy = xs @ y.T
                d2 = np.maximum(xx + (y * y).sum(1)[None] - 2 * xy, 1e-12)
                dist = np.sqrt(d2)
                nu = (ns @ y.T - nx) / dist
                cos_x = np.maximum(nu, 0)
                cos_y = (xs @ a.T - (a * y).sum(1)[None]) / dist
                g = cos_x * lobe_emission(cos_y, lighting.lobe) / d2
                vis = np.ones(g.shape, dtype=bool)
                for i in range(len(spheres)):
                    c = centres[i]
                    # (c - x).(y - x) = c.y - c.x - x.y + |x|^2
                    b = ((y @ c)[None] - (xs @ c)[:, None] - xy + xx) / dist
                    vis &= ~_blocked(b, c2[:, i, None], dist, sk, i)
                E[sl] += (g * vis) @ Ik
                E0[sl] += g @ Ik
                if gloss:
                    uv = (vs @ y.T - (vs * xs).sum(1)[:, None]) / dist
                    nh = (nu + nv) / np.sqrt(np.maximum(2 + 2 * uv, 1e-12))
                    G[sl] += (np.clip(nh, 0, 1) ** m * g * vis) @ Ik
    return E, E0, G


def _lookup(env, dirs):
    h, w = env.shape[:2]
    u, v = direction_to_uv(dirs)
    c = np.clip((np.asarray(u) * w).astype(np.int64) % w, 0, w - 1)
    r = np.clip((np.asarray(v) * h).astype(np.int64), 0, h - 1)
    return np.asarray(env, dtype=np.float64)[r, c]


def camera_rays(cam: Camera, width: int, height: int):
    """The pinhole camera's eye and the unit direction of each pixel's ray,
    ``(height * width, 3)`` in row order from the top left."""
    eye = np.asarray(cam.eye, dtype=np.float64)
    f = np.asarray(cam.target, dtype=np.float64) - eye
    f /= np.linalg.norm(f)
    right = np.cross(f, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    t = np.tan(np.radians(cam.fov_deg) / 2)
    xs = ((np.arange(width) + 0.5) / width * 2 - 1) * t
    ys = (1 - (np.arange(height) + 0.5) / height * 2) * t * height / width
    X, Y = np.meshgrid(xs, ys)
    d = f[None, None] + X[..., None] * right + Y[..., None] * up
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    return eye, d.reshape(-1, 3)


def intersect_scene(eye, d, scene: Scene):
    """Nearest hit of the rays from ``eye`` along ``d`` with the scene: ``(t,
    object index)``, the index -1 for none, ``0 .. S-1`` a sphere, ``S`` the
    ground."""
    P = len(d)
    t_best = np.full(P, np.inf)
    obj = np.full(P, -1, dtype=np.int64)
    for i, s in enumerate(scene.spheres):
        oc = eye - np.asarray(s.centre, dtype=np.float64)
        b = d @ oc
        c = oc @ oc - s.radius ** 2
        disc = b * b - c
        t = -b - np.sqrt(np.maximum(disc, 0.0))
        hit = (disc > 0) & (t > 1e-6) & (t < t_best)
        t_best[hit], obj[hit] = t[hit], i
    if scene.ground is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (scene.ground - eye[1]) / d[:, 1]
        p = eye[None] + t[:, None] * d
        r = np.hypot(p[:, 0], p[:, 2])
        hit = (t > 1e-6) & (t < t_best) & (r < scene.ground_radius)
        t_best[hit], obj[hit] = t[hit], len(scene.spheres)
    return t_best, obj


def shade(points, normals, views, sphere: TestSphere, lighting: Lighting, spheres=(),
          skip=None):
    """Outgoing radiance of a test sphere's surface points toward the eye
    (the diffuse and Blinn-Phong parts; :func:`reflection` adds a
    reflection lobe)."""
    rho = np.asarray(sphere.albedo, dtype=np.float64)
    if not rho.any() and sphere.specular == 0:
        return np.zeros((len(points), 3))
    want_gloss = sphere.specular > 0
    E, _, G = irradiance(points, normals, lighting, spheres,
                         views=views if want_gloss else None,
                         exponent=sphere.exponent if want_gloss else None, skip=skip)
    out = rho * E / np.pi
    if want_gloss:
        m = sphere.exponent
        out = out + sphere.specular * (m + 8) / (8 * np.pi) * G
    return out


def lobe_directions(normals, reflected, gloss: float, samples: int = 64):
    """Directions of a reflection lobe: the reflected direction itself for a
    mirror (``gloss`` 0), else ``samples`` directions drawn from the
    normalised Phong lobe ``(m + 1) / (2 pi) cos^m`` around it (stratified,
    the same pattern at every point); those below the surface are flagged.

    Returns
    -------
    dirs : (P, G, 3) ndarray
    valid : (P, G) bool ndarray
    """
    r = np.asarray(reflected, dtype=np.float64).reshape(-1, 1, 3)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 1, 3)
    if gloss <= 0:
        return r, np.ones(r.shape[:2], dtype=bool)
    k = np.arange(samples)
    cos_a = ((k + 0.5) / samples) ** (1.0 / (gloss + 1.0))
    sin_a = np.sqrt(np.maximum(1 - cos_a * cos_a, 0))
    phi = k * np.pi * (3 - np.sqrt(5))
    a = np.where(np.abs(r[..., :1]) < 0.9, [[[1.0, 0.0, 0.0]]], [[[0.0, 1.0, 0.0]]])
    t = np.cross(r, a)
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    b = np.cross(r, t)
    d = (cos_a[None, :, None] * r + (sin_a * np.cos(phi))[None, :, None] * t
         + (sin_a * np.sin(phi))[None, :, None] * b)
    return d, (d * n).sum(-1) > 0


def reflection(points, normals, views, sphere: TestSphere, lighting: Lighting,
               samples: int = 64) -> np.ndarray:
    """Radiance a test sphere's reflection lobe sends to the eye: ``mirror``
    times the lobe's mean of what its rays see -- the proxies and past them
    their dome (``lighting.proxies``), else ``lighting.environment`` at
    infinity -- plus, for a glossy lobe, the point lights as highlights
    (``mirror (m + 1) / (2 pi) cos^m`` of each light's irradiance at normal
    incidence; a perfect mirror shows no point). Other test objects are not
    reflected."""
    n = np.asarray(normals, dtype=np.float64)
    v = np.asarray(views, dtype=np.float64)
    r = 2 * (n * v).sum(1, keepdims=True) * n - v
    dirs, valid = lobe_directions(n, r, sphere.gloss, samples)
    P, G = valid.shape
    flat = dirs.reshape(-1, 3)
    env = lighting.environment if lighting.environment is not None else lighting.dome
    if lighting.proxies is not None:
        from .proxy_light import trace_radiance
        L = trace_radiance(lighting.proxies, np.repeat(points, G, axis=0), flat, dome=env)
    elif env is not None:
        L = _lookup(env, flat)
    else:
        L = np.zeros((P * G, 3))
    out = (L.reshape(P, G, 3) * valid[..., None]).sum(1) / G
    if sphere.gloss > 0 and lighting.proxies is None and lighting.lights is not None \
            and len(lighting.lights):
        ls, m = lighting.lights, sphere.gloss
        x = np.asarray(points, dtype=np.float64)
        for k0 in range(0, len(ls), 512):
            y = ls.positions[k0:k0 + 512]
            vv = y[None] - x[:, None]
            d2 = np.maximum((vv * vv).sum(-1), 1e-12)
            u = vv / np.sqrt(d2)[..., None]
            cos_y = -(u * ls.axes[k0:k0 + 512][None]).sum(-1)
            lobe = (m + 1) / (2 * np.pi) * np.maximum((u * r[:, None]).sum(-1), 0) ** m
            g = lobe_emission(cos_y, lighting.lobe) / d2 * lobe * ((u * n[:, None]).sum(-1) > 0)
            out += g @ ls.intensity[k0:k0 + 512]
    return sphere.mirror * out


def render(scene: Scene, lighting: Lighting, camera: Camera, background,
           width: int = 320, height: int = 200) -> np.ndarray:
    """Render ``scene`` under ``lighting``; (height, width, 3) linear radiance.

    ``background`` (lat-long) is what the camera sees where it hits no test
    object and what the shadow catcher darkens.
    """
    eye, d = camera_rays(camera, width, height)
    t, obj = intersect_scene(eye, d, scene)
    img = _lookup(background, d)
    hitp = eye[None] + np.where(np.isfinite(t), t, 0.0)[:, None] * d
    for i, s in enumerate(scene.spheres):
        sel = np.nonzero(obj == i)[0]
        if len(sel) == 0:
            continue
        p = hitp[sel]
        nrm = (p - np.asarray(s.centre)) / s.radius
        p = p + 1e-5 * nrm
        img[sel] = shade(p, nrm, -d[sel], s, lighting, scene.spheres, skip=i)
        if s.mirror > 0:
            img[sel] += reflection(p, nrm, -d[sel], s, lighting)
    sel = np.nonzero(obj == len(scene.spheres))[0]
    if len(sel):
        # traced proxies cost ~2000 rays a point: the shadow catcher's ratio
        # (smooth but for the spheres' shadows) is computed once per 2 x 2
        # pixels there
        step = 2 if lighting.proxies is not None else 1
        block = (sel // width) // step * width + (sel % width) // step
        _, first, back = np.unique(block, return_index=True, return_inverse=True)
        p = hitp[sel[first]] + np.array([0.0, 1e-5, 0.0])
        nrm = np.tile([0.0, 1.0, 0.0], (len(p), 1))
        E, E0, _ = irradiance(p, nrm, lighting, scene.spheres)
        ratio = np.where(E0 > 0, E / np.maximum(E0, 1e-30), 1.0)
        img[sel] = img[sel] * np.clip(ratio, 0.0, 1.0)[back.reshape(-1)]
    return img.reshape(height, width, 3)


def default_scene(ground: float | None = -1.0) -> Scene:
    """Diffuse spheres, a mirror (chrome) and a glossy one at several
    offsets from the probe centre,
    standing on the ground (or floating at the centre's height without one)."""
    r = 0.22
    base = (ground + r) if ground is not None and ground > -2.5 else 0.0
    spheres = [TestSphere((-0.9, base, -0.2), r, (0.8, 0.8, 0.8)),
               TestSphere((0.0, base, 0.5), r, (0.8, 0.8, 0.8)),
               TestSphere((0.9, base, -0.2), r, (0.8, 0.8, 0.8)),
               TestSphere((-0.45, base, -1.0), r, (0.0, 0.0, 0.0), mirror=0.9),
               TestSphere((0.45, base, -1.0), r, (0.3, 0.15, 0.08), mirror=0.5, gloss=150.0)]
    return Scene(spheres=spheres, ground=ground if ground is not None and ground > -2.5 else None)


def default_camera(scene: Scene) -> Camera:
    """Looking at the spheres from 2 m in front, slightly above."""
    y = scene.spheres[0].centre[1] if scene.spheres else 0.0
    return Camera(eye=(0.0, y + 0.9, 2.0), target=(0.0, y, -0.3), fov_deg=55.0)
