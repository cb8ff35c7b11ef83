"""The print process: a :class:`~labtool.patterns.layout.Layout` rasterised into a reflectance
texture of the sheet.

Independent of ``labtool.sim.render``: ink is found from signed distance fields (SDF, mm,
negative inside the ink) evaluated at texel centres, and each texel's ink coverage is the exact
area of the texel square on the ink side of the SDF's local tangent line (a half-plane model,
exact along straight edges, very close along curves). Ink spread is an offset of the SDF, so a
positive spread grows every ink boundary outwards by that many millimetres (convex corners get
rounded, as real toner spread does).

Texture convention: row 0 is the top of the sheet (largest target ``y``), column 0 its left edge;
texel ``(row, col)`` has its centre at ``x = x0 + (col + 0.5) s``, ``y = y1 - (row + 0.5) s``
(mm, target frame), so the texel index of a point is ``col = (x - x0)/s - 0.5`` (pixel centres at
integer coordinates, as in OpenCV's ``remap``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from ...patterns.layout import Disc, Layout, Polygon


@dataclass(frozen=True)
class Capsule:
    """A segment ``p``-``q`` (mm) thickened by ``radius`` (mm): a pen or a finger lying on the plane."""

    p: tuple[float, float]
    q: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class TextureGrid:
    """A texel grid on the plane: top-left corner ``(x0, y1)`` mm, texel size ``texel_mm``,
    ``shape = (rows, cols)``. See the module docstring for the index convention."""

    x0: float
    y1: float
    texel_mm: float
    shape: tuple[int, int]

    @classmethod
    def covering(cls, bounds: tuple[float, float, float, float], texel_mm: float) -> TextureGrid:
        """The grid of whole texels covering ``bounds = (xmin, ymin, xmax, ymax)`` mm."""
        xmin, ymin, xmax, ymax = bounds
        cols = int(np.ceil((xmax - xmin) / texel_mm - 1e-9))
        rows = int(np.ceil((ymax - ymin) / texel_mm - 1e-9))
        return cls(float(xmin), float(ymax), float(texel_mm), (rows, cols))

    def to_texel(self, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Plane points (mm) to fractional ``(col, row)`` texel coordinates."""
        return (X - self.x0) / self.texel_mm - 0.5, (self.y1 - Y) / self.texel_mm - 0.5

    def window(self, bbox: tuple[float, float, float, float]) -> tuple[slice, slice] | None:
        """Row and column slices of the texels whose centres may lie in ``bbox`` (mm), or None."""
        s = self.texel_mm
        c0 = max(int(np.floor((bbox[0] - self.x0) / s - 1)), 0)
        c1 = min(int(np.ceil((bbox[2] - self.x0) / s + 1)), self.shape[1])
        r0 = max(int(np.floor((self.y1 - bbox[3]) / s - 1)), 0)
        r1 = min(int(np.ceil((self.y1 - bbox[1]) / s + 1)), self.shape[0])
        if c1 <= c0 or r1 <= r0:
            return None
        return slice(r0, r1), slice(c0, c1)

    def centres(self, rows: slice, cols: slice) -> tuple[np.ndarray, np.ndarray]:
        """Texel-centre coordinates ``X, Y`` (mm), arrays of the window's shape."""
        s = self.texel_mm
        x = self.x0 + (np.arange(cols.start, cols.stop) + 0.5) * s
        y = self.y1 - (np.arange(rows.start, rows.stop) + 0.5) * s
        return np.meshgrid(x, y)


# -- signed distance fields (mm, negative inside) with the outward unit normal ----------------
def _sides(V: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices made anticlockwise, side vectors and outward unit normals of a polygon."""
    V = np.asarray(V, float)
    if np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1]) < 0:
        V = V[::-1]
    e = np.roll(V, -1, axis=0) - V
    return V, e, np.c_[e[:, 1], -e[:, 0]] / np.linalg.norm(e, axis=1)[:, None]


def polygon_sdf(V: np.ndarray, X: np.ndarray, Y: np.ndarray, band: float = np.inf) -> tuple[np.ndarray, ...]:
    """Signed distance and outward normal ``(d, nx, ny)`` of a convex polygon ``V`` (N, 2) mm.

    Exact inside and within ``band`` mm outside (distance to the nearest side or vertex);
    farther out ``d`` is only a lower bound (the largest side distance). Either vertex order.
    """
    V, e, n = _sides(V)
    P = np.stack([X, Y], axis=-1)[..., None, :] - V  # (..., K, 2) from each vertex
    dh = np.einsum("...kj,kj->...k", P, n)
    k = np.argmax(dh, axis=-1)
    d = np.take_along_axis(dh, k[..., None], axis=-1)[..., 0]
    nx, ny = n[k, 0], n[k, 1]
    out = (d > 0) & (d < band)
    if np.any(out):  # exact distance to the boundary segments outside, near the polygon
        Po = P[out]
        s_ = np.clip(np.einsum("nkj,kj->nk", Po, e) / np.einsum("kj,kj->k", e, e), 0.0, 1.0)
        r = Po - s_[..., None] * e  # (n, K, 2) from the nearest point of each side
        dist = np.hypot(r[..., 0], r[..., 1])
        j = np.argmin(dist, axis=1)
        best = dist[np.arange(len(j)), j]
        d[out] = best
        nx[out], ny[out] = r[np.arange(len(j)), j, 0] / best, r[np.arange(len(j)), j, 1] / best
    return d, nx, ny


def disc_sdf(disc: Disc, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, ...]:
    """Signed distance and outward normal of a disc, or of a ring when ``inner_radius > 0``."""
    dx, dy = X - disc.centre[0], Y - disc.centre[1]
    r = np.maximum(np.hypot(dx, dy), 1e-12)
    ux, uy = dx / r, dy / r
    d_out = r - disc.radius
    if disc.inner_radius <= 0:
        return d_out, ux, uy
    d_in = disc.inner_radius - r
    inner = d_in > d_out
    return np.where(inner, d_in, d_out), np.where(inner, -ux, ux), np.where(inner, -uy, uy)


def capsule_sdf(c: Capsule, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, ...]:
    """Signed distance and outward normal of a :class:`Capsule`."""
    ax, ay = c.p
    ex, ey = c.q[0] - ax, c.q[1] - ay
    s = np.clip(((X - ax) * ex + (Y - ay) * ey) / max(ex * ex + ey * ey, 1e-12), 0.0, 1.0)
    dx, dy = X - (ax + s * ex), Y - (ay + s * ey)
    r = np.maximum(np.hypot(dx, dy), 1e-12)
    return r - c.radius, dx / r, dy / r


def shape_bbox(shape: Polygon | Disc | Capsule) -> tuple[float, float, float, float]:
    """Bounding box ``(xmin, ymin, xmax, ymax)`` mm of a shape."""
    if isinstance(shape, Polygon):
        V = np.asarray(shape.vertices, float)
        return (*V.min(0), *V.max(0))
    if isinstance(shape, Disc):
        (cx, cy), r = shape.centre, shape.radius
        return (cx - r, cy - r, cx + r, cy + r)
    r = shape.radius
    return (min(shape.p[0], shape.q[0]) - r, min(shape.p[1], shape.q[1]) - r,
            max(shape.p[0], shape.q[0]) + r, max(shape.p[1], shape.q[1]) + r)


def box_coverage(t: np.ndarray, nx: np.ndarray, ny: np.ndarray) -> np.ndarray:
    """Area fraction of a unit texel square whose centre lies ``t`` texels inside a straight
    boundary with unit normal ``(nx, ny)`` (the CDF of the sum of two uniform variables)."""
    a = np.maximum(np.abs(nx), np.abs(ny))
    b = np.maximum(np.minimum(np.abs(nx), np.abs(ny)), 1e-9)
    x = t + 0.5 * (a + b)
    low = x * x / (2 * a * b)
    mid = (x - 0.5 * b) / a
    high = 1 - (a + b - x) ** 2 / (2 * a * b)
    cov = np.where(x < b, low, np.where(x < a, mid, high))
    return np.clip(np.where(x <= 0, 0.0, np.where(x >= a + b, 1.0, cov)), 0.0, 1.0)


Shape = Polygon | Disc | Capsule


def _sdf(shape: Shape, X: np.ndarray, Y: np.ndarray, band: float) -> tuple[np.ndarray, ...]:
    if isinstance(shape, Polygon):
        return polygon_sdf(shape.vertices, X, Y, band)
    if isinstance(shape, Disc):
        return disc_sdf(shape, X, Y)
    if isinstance(shape, Capsule):
        return capsule_sdf(shape, X, Y)
    raise TypeError(f"cannot print a {type(shape).__name__}")


def _distance_bound(shape: Shape, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """A cheap lower bound of the signed distance, exact where it is <= 0 (the largest side
    distance of a convex polygon; the exact distance of the other shapes)."""
    if not isinstance(shape, Polygon):
        return _sdf(shape, X, Y, 0.0)[0]
    V, _, n = _sides(shape.vertices)
    d = np.full(X.shape, -np.inf, X.dtype)
    for (nx, ny), (vx, vy) in zip(n, V, strict=True):
        np.maximum(d, nx * X + ny * Y - (nx * vx + ny * vy), out=d)
    return d


def rasterise(
    shapes: Iterable[Shape],
    grid: TextureGrid,
    spread_mm: float = 0.0,
    spread_feed_mm: float = 0.0,
) -> np.ndarray:
    """Ink coverage (rows, cols) float32 in [0, 1] of the union of ``shapes`` on ``grid``.

    ``spread_mm`` offsets every boundary outwards (negative: inwards); ``spread_feed_mm`` adds
    ``spread_feed_mm * |n_y|`` for a boundary of outward normal ``n`` (printers' dot gain is
    often larger along the paper feed, the sheet's y axis). Overlapping shapes: the maximum of
    their coverages. Only texels within a texel of a boundary get the exact SDF and its normal.
    """
    cov = np.zeros(grid.shape, np.float32)
    s = grid.texel_mm
    lo, hi = min(spread_mm, spread_mm + spread_feed_mm), max(spread_mm, spread_mm + spread_feed_mm)
    full = min(lo - s, 0.0)  # at most this far outside: the texel is inked whole
    grow = max(hi, 0.0) + 2 * s
    for shape in shapes:
        x0, y0, x1, y1 = shape_bbox(shape)
        win = grid.window((x0 - grow, y0 - grow, x1 + grow, y1 + grow))
        if win is None:
            continue
        X, Y = grid.centres(*win)
        d0 = _distance_bound(shape, X, Y)
        c = (d0 <= full).astype(np.float32)
        band = (d0 > full) & (d0 < hi + s)
        if np.any(band):
            d, nx, ny = _sdf(shape, X[band], Y[band], grow)
            c[band] = box_coverage((spread_mm + spread_feed_mm * np.abs(ny) - d) / s, nx, ny)
        np.maximum(cov[win], c, out=cov[win])
    return cov


def fractal_noise(
    shape: tuple[int, int],
    rng: np.random.Generator,
    period: float,
    octaves: int = 4,
    persistence: float = 0.6,
    stretch: tuple[float, float] = (1.0, 1.0),
) -> np.ndarray:
    """Zero-mean, unit-rms smooth noise (float32, ``shape``): ``octaves`` layers of bicubically
    upsampled white noise, the coarsest with features of ``period`` cells, each next layer at half
    the period and ``persistence`` times the amplitude. ``stretch = (sx, sy)`` elongates the
    features along x or y (wood grain, paper fibres)."""
    rows, cols = shape
    out = np.zeros(shape, np.float32)
    amp = 1.0
    for k in range(octaves):
        p = max(period / 2**k, 1.0)
        gc = max(int(np.ceil(cols / (p * stretch[0]))) + 3, 2)
        gr = max(int(np.ceil(rows / (p * stretch[1]))) + 3, 2)
        coarse = rng.standard_normal((gr, gc)).astype(np.float32)
        out += amp * cv2.resize(coarse, (cols, rows), interpolation=cv2.INTER_CUBIC)
        amp *= persistence
    out -= out.mean()
    return out / max(float(out.std()), 1e-12)


@dataclass(frozen=True)
class PrintSettings:
    """How the sheet was printed.

    texel_mm: texture resolution (mm per texel).
    ink_spread_mm: signed offset of every ink boundary (positive grows the ink), mm.
    ink_spread_feed_mm: extra spread of boundaries facing the sheet's y axis (feed), mm.
    print_blur_mm: Gaussian sigma of the print itself (toner scatter), mm; 0 = none.
    ink_reflectance, paper_reflectance: diffuse reflectances in [0, 1].
    paper_texture: relative rms of the paper's reflectance mottle (e.g. 0.02).
    toner_variation: relative rms of low-frequency toner density variation (e.g. 0.15).
    """

    texel_mm: float = 0.1
    ink_spread_mm: float = 0.0
    ink_spread_feed_mm: float = 0.0
    print_blur_mm: float = 0.0
    ink_reflectance: float = 0.05
    paper_reflectance: float = 0.85
    paper_texture: float = 0.0
    toner_variation: float = 0.0


@dataclass(frozen=True)
class PrintedSheet:
    """A printed sheet: ``reflectance`` (rows, cols) float32 on ``grid``, the sheet rectangle
    ``bounds`` (mm, target frame) and the ink ``coverage`` before reflectance mapping."""

    reflectance: np.ndarray
    coverage: np.ndarray
    grid: TextureGrid
    bounds: tuple[float, float, float, float]


def print_layout(layout: Layout, settings: PrintSettings, rng: np.random.Generator) -> PrintedSheet:
    """Print ``layout`` (its ``shapes`` only, margin text is not rendered) onto its page."""
    bounds = layout.page_bounds()
    grid = TextureGrid.covering(bounds, settings.texel_mm)
    cov = rasterise(layout.shapes, grid, settings.ink_spread_mm, settings.ink_spread_feed_mm)
    if settings.print_blur_mm > 0:
        cov = cv2.GaussianBlur(cov, (0, 0), settings.print_blur_mm / settings.texel_mm)
    r_paper, r_toner = rng.spawn(2)
    paper = np.full(grid.shape, settings.paper_reflectance, np.float32)
    if settings.paper_texture > 0:
        fine = fractal_noise(grid.shape, r_paper, 2.0 / settings.texel_mm, octaves=4, stretch=(1.0, 2.0))
        paper *= 1 + settings.paper_texture * fine
    ink = np.full(grid.shape, settings.ink_reflectance, np.float32)
    if settings.toner_variation > 0:
        slow = fractal_noise(grid.shape, r_toner, 25.0 / settings.texel_mm, octaves=3, stretch=(3.0, 1.0))
        ink *= np.clip(1 + settings.toner_variation * slow, 0.2, 3.0)
    refl = paper + cov * (ink - paper)
    return PrintedSheet(np.clip(refl, 0, 1).astype(np.float32), cov, grid, bounds)
