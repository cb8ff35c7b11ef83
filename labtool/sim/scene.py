"""Scene objects of the simulated lab: planes that can be hit by camera rays and shaded.

Every object has a pose ``R_world_obj, t_world_obj`` (``X_world = R_world_obj @ x_obj +
t_world_obj``) and lives in its own plane ``z_obj = 0``; its front faces ``+z_obj``. Lengths in
mm. Radiance is linear, 1.0 = a perfect white diffuser under unit illumination.

The ray caster (:mod:`labtool.sim.raycast`) asks each object for the ray parameter of its hit and
then for the radiance there; objects that reflect (mirrors, added later) call back into the caster.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..patterns.layout import Disc, Layout, Polygon

if TYPE_CHECKING:  # pragma: no cover
    from .raycast import Tracer

_EPS = 1e-9


@dataclass
class PlanarObject:
    """Base of all planar objects. Subclasses define :meth:`contains` and :meth:`radiance`."""

    name: str
    R_world_obj: np.ndarray = field(default_factory=lambda: np.eye(3))
    t_world_obj: np.ndarray = field(default_factory=lambda: np.zeros(3))
    two_sided: bool = False
    antialias: bool = True  # supersample radiance steps inside this object (False for backdrops)

    def __post_init__(self) -> None:
        self.R_world_obj = np.asarray(self.R_world_obj, float)
        self.t_world_obj = np.asarray(self.t_world_obj, float)

    def intersect(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ray parameters ``s`` (N,) of the hits (``inf`` where missed) and local hit points (N, 2)
        (only meaningful where ``s`` is finite)."""
        R = self.R_world_obj.astype(d.dtype)
        ol = ((o - self.t_world_obj) @ self.R_world_obj).astype(d.dtype)
        dz = d @ R[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -ol[..., 2] / dz
        ok = s > _EPS  # also drops NaN and rays parallel to the plane
        if not self.two_sided:
            ok &= dz < 0
        xy = np.zeros((len(d), 2), d.dtype)
        idx = np.flatnonzero(ok)
        if idx.size:
            di = d[idx]
            si = s[idx]
            oi = ol if ol.ndim == 1 else ol[idx]
            xy[idx, 0] = oi[..., 0] + si * (di @ R[:, 0])
            xy[idx, 1] = oi[..., 1] + si * (di @ R[:, 1])
            ok[idx] = self.contains(xy[idx])
        s[~ok] = np.inf
        return s, xy

    def normal_world(self) -> np.ndarray:
        """Front normal (3,) in the world frame."""
        return self.R_world_obj[:, 2].copy()

    def contains(self, xy: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def radiance(
        self, tracer: Tracer, o: np.ndarray, d: np.ndarray, s: np.ndarray, xy: np.ndarray, depth: int
    ) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


def layout_reflectance(layout: Layout, xy: np.ndarray, paper: float, ink: float) -> np.ndarray:
    """Reflectance (N,) of a printed :class:`Layout` at target-frame points ``xy`` (N, 2) mm."""
    inked = np.zeros(len(xy), bool)
    for shape in layout.shapes:
        if isinstance(shape, Polygon):
            V = shape.vertices
            lo, hi = V.min(0), V.max(0)
            cand = np.flatnonzero(
                (xy[:, 0] >= lo[0]) & (xy[:, 0] <= hi[0]) & (xy[:, 1] >= lo[1]) & (xy[:, 1] <= hi[1])
            )
            if cand.size == 0:
                continue
            p = xy[cand]
            inside = np.ones(len(cand), bool)
            n = len(V)
            for k in range(n):
                a, b = V[k], V[(k + 1) % n]
                # anticlockwise polygon: inside is to the left of each edge
                inside &= (b[0] - a[0]) * (p[:, 1] - a[1]) - (b[1] - a[1]) * (p[:, 0] - a[0]) >= 0
            inked[cand[inside]] = True
        elif isinstance(shape, Disc):
            r2 = (xy[:, 0] - shape.centre[0]) ** 2 + (xy[:, 1] - shape.centre[1]) ** 2
            inked |= (r2 <= shape.radius**2) & (r2 >= shape.inner_radius**2)
    return np.where(inked, ink, paper)


def _convex_sdf(V: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (N,) of ``p`` (N, 2) to an anticlockwise convex polygon (negative inside;
    exact inside and next to the sides) and the outward normal (N, 2) of the nearest side."""
    e = np.roll(V, -1, axis=0) - V
    nrm = np.c_[e[:, 1], -e[:, 0]] / np.linalg.norm(e, axis=1)[:, None]  # outward for anticlockwise
    dist = np.einsum("nkj,kj->nk", p[:, None, :] - V[None], nrm)
    k = np.argmax(dist, axis=1)
    return dist[np.arange(len(p)), k], nrm[k]


def layout_coverage(layout: Layout, xy: np.ndarray, du: np.ndarray, dv: np.ndarray) -> np.ndarray:
    """Ink coverage (N,) in [0, 1] of the sample cells centred at ``xy`` (N, 2) mm, whose sides
    map to the in-plane vectors ``du``, ``dv`` (N, 2) mm.

    Each shape's signed distance field ``f`` is integrated over the cell along its gradient: the
    cell covers ``f`` values over a width ``|grad f . du| + |grad f . dv|``, and the covered
    fraction is a linear ramp over that width (exact for an axis-aligned straight edge, a close and
    symmetric approximation at other angles, so edge positions stay unbiased). Overlapping shapes
    combine by the maximum.
    """
    cov = np.zeros(len(xy))
    span = np.abs(du).sum(axis=1) + np.abs(dv).sum(axis=1)
    margin = float(span.max()) if len(span) else 0.0
    for shape in layout.shapes:
        if isinstance(shape, Polygon):
            V = shape.vertices
            lo, hi = V.min(0) - margin, V.max(0) + margin
        else:
            r = shape.radius + margin
            lo, hi = np.array(shape.centre) - r, np.array(shape.centre) + r
        cand = np.flatnonzero(
            (xy[:, 0] >= lo[0]) & (xy[:, 0] <= hi[0]) & (xy[:, 1] >= lo[1]) & (xy[:, 1] <= hi[1])
        )
        if cand.size == 0:
            continue
        p = xy[cand]
        if isinstance(shape, Polygon):
            f, g = _convex_sdf(shape.vertices, p)
        else:
            c = np.asarray(shape.centre, float)
            rv = p - c
            r = np.linalg.norm(rv, axis=1)
            radial = rv / np.maximum(r, 1e-12)[:, None]
            f, g = r - shape.radius, radial
            if shape.inner_radius > 0:
                inner = shape.inner_radius - r
                use_inner = inner > f
                f = np.where(use_inner, inner, f)
                g = np.where(use_inner[:, None], -radial, radial)
        width = (
            np.abs(np.einsum("ij,ij->i", g, du[cand])) + np.abs(np.einsum("ij,ij->i", g, dv[cand])) + 1e-12
        )
        cov[cand] = np.maximum(cov[cand], np.clip(0.5 - f / width, 0.0, 1.0))
    return cov


@dataclass
class PrintedSheet(PlanarObject):
    """A printed pattern (:class:`Layout`) on a sheet of paper, lit by the scene's lights.

    The sheet outline is the layout's page; ``paper`` and ``ink`` are diffuse reflectances.
    """

    layout: Layout | None = None
    paper: float = 0.85
    ink: float = 0.06

    def contains(self, xy: np.ndarray) -> np.ndarray:
        x0, y0, x1, y1 = self.layout.page_bounds()
        return (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)

    def radiance(self, tracer, o, d, s, xy, depth):
        diff = tracer.hit_differentials(d, s, self, depth)
        if diff is None:
            rho = layout_reflectance(self.layout, xy, self.paper, self.ink)
        else:  # the ink integrated over each sample's cell
            rho = self.paper - (self.paper - self.ink) * layout_coverage(self.layout, xy.astype(float), *diff)
        return rho * tracer.scene.irradiance(o, d, s, self.normal_world())


@dataclass
class FlatPolygon(PlanarObject):
    """A uniformly grey convex polygon (an occluder, a hand, a tool), ``vertices`` (N, 2) mm."""

    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    reflectance: float = 0.4
    two_sided: bool = True

    def contains(self, xy: np.ndarray) -> np.ndarray:
        V = np.asarray(self.vertices, float)
        inside = np.ones(len(xy), bool)
        for k in range(len(V)):
            a, b = V[k], V[(k + 1) % len(V)]
            inside &= (b[0] - a[0]) * (xy[:, 1] - a[1]) - (b[1] - a[1]) * (xy[:, 0] - a[0]) >= 0
        return inside

    def radiance(self, tracer, o, d, s, xy, depth):
        return self.reflectance * tracer.scene.irradiance(o, d, s, self.normal_world())


@dataclass
class TexturedWall(PlanarObject):
    """An unbounded background plane with a bitmap texture (e.g. :func:`clutter_texture`).

    ``texture`` (H, W) float reflectance covers ``[-extent_mm, extent_mm]^2``; sampling is bilinear.
    """

    texture: np.ndarray = field(default_factory=lambda: np.full((2, 2), 0.5))
    extent_mm: float = 3000.0  # the texture is sampled at its nearest texel
    two_sided: bool = True
    antialias: bool = False

    def contains(self, xy: np.ndarray) -> np.ndarray:
        return np.ones(len(xy), bool)

    def radiance(self, tracer, o, d, s, xy, depth):
        tex = self.texture
        h, w = tex.shape
        # nearest texel: the wall is background, never measured
        j = np.clip(((xy[:, 0] / self.extent_mm * 0.5 + 0.5) * (w - 1) + 0.5).astype(np.int32), 0, w - 1)
        i = np.clip(((0.5 - xy[:, 1] / self.extent_mm * 0.5) * (h - 1) + 0.5).astype(np.int32), 0, h - 1)
        return tex[i, j] * tracer.scene.irradiance(o, d, s, self.normal_world())


def clutter_texture(rng: np.random.Generator, size: int = 1024, n_shapes: int = 60) -> np.ndarray:
    """A cluttered reflectance bitmap (size, size) in [0.05, 0.95]: smooth noise with random
    rectangles, discs, polygons and lines, to stress pattern detectors."""
    import cv2

    base = rng.uniform(0.2, 0.8, (size // 32, size // 32)).astype(np.float32)
    img = cv2.resize(base, (size, size), interpolation=cv2.INTER_CUBIC)
    for _ in range(n_shapes):
        val = float(rng.uniform(0.03, 0.95))
        kind = rng.integers(4)
        c = rng.uniform(0, size, 2)
        if kind == 0:
            wh = rng.uniform(size * 0.02, size * 0.2, 2)
            box = cv2.boxPoints(
                ((float(c[0]), float(c[1])), (float(wh[0]), float(wh[1])), float(rng.uniform(0, 180)))
            )
            cv2.fillConvexPoly(img, box.astype(np.int32), val, lineType=cv2.LINE_AA)
        elif kind == 1:
            cv2.circle(
                img, (int(c[0]), int(c[1])), int(rng.uniform(size * 0.01, size * 0.1)), val, -1, cv2.LINE_AA
            )
        elif kind == 2:
            n = int(rng.integers(3, 9))
            ang = np.sort(rng.uniform(0, 2 * np.pi, n))
            r = rng.uniform(size * 0.02, size * 0.1)
            pts = np.c_[c[0] + r * np.cos(ang), c[1] + r * np.sin(ang)].astype(np.int32)
            cv2.fillPoly(img, [pts], val, lineType=cv2.LINE_AA)
        else:
            p2 = c + rng.uniform(-size * 0.3, size * 0.3, 2)
            cv2.line(
                img,
                (int(c[0]), int(c[1])),
                (int(p2[0]), int(p2[1])),
                val,
                int(rng.integers(1, 6)),
                cv2.LINE_AA,
            )
    return np.clip(img, 0.05, 0.95)


@dataclass
class Projector:
    """A pinhole light source projecting ``image`` (H, W) in [0, 1] (a DLP projector).

    ``K`` (3, 3) px and the world-to-projector pose ``x_proj = R_proj_world X + t_proj_world``;
    ``power`` scales the irradiance it adds. No shadows are cast (v1).
    """

    K: np.ndarray
    R_proj_world: np.ndarray
    t_proj_world: np.ndarray
    image: np.ndarray
    power: float = 1.0

    def irradiance(self, X: np.ndarray) -> np.ndarray:
        Xp = X @ self.R_proj_world.T + self.t_proj_world
        z = Xp[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.K[0, 0] * Xp[:, 0] / z + self.K[0, 1] * Xp[:, 1] / z + self.K[0, 2]
            v = self.K[1, 1] * Xp[:, 1] / z + self.K[1, 2]
        img = np.asarray(self.image, float)
        h, w = img.shape[:2]
        ok = (z > 0) & (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)
        out = np.zeros(len(X))
        # nearest projector pixel: a DLP pixel is a uniformly lit square
        iu = np.clip(np.rint(u[ok]).astype(int), 0, w - 1)
        iv = np.clip(np.rint(v[ok]).astype(int), 0, h - 1)
        out[ok] = self.power * (img[iv, iu] if img.ndim == 2 else img[iv, iu].mean(-1))
        return out


@dataclass
class Scene:
    """Objects, lights and the radiance of rays that hit nothing.

    ``ambient`` is the uniform illumination (1.0 = paper at its reflectance); projectors add to it.
    """

    objects: list[PlanarObject] = field(default_factory=list)
    ambient: float = 1.0
    projectors: list[Projector] = field(default_factory=list)
    background: float = 0.3

    def irradiance(
        self, o: np.ndarray, d: np.ndarray, s: np.ndarray, normal: np.ndarray
    ) -> np.ndarray | float:
        """Illumination at the hit points ``o + s d`` (rays as in :meth:`Tracer.trace`) on a surface
        with front ``normal`` (3,): a scalar when only ambient light is present, else (N,)."""
        if not self.projectors:
            return self.ambient
        X = o.astype(float) + s[:, None].astype(float) * d
        E = np.full(len(d), self.ambient)
        for p in self.projectors:
            E += p.irradiance(X)
        return E

    def find(self, name: str) -> PlanarObject:
        """The object called ``name`` (KeyError if absent)."""
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise KeyError(name)
