"""A desk scene: the printed sheet lying on a desk (the plane ``Z = 0`` of the target frame,
extended), with clutter and decoys on the desk, a lamp's soft shading and an optional occluder.

Everything is in the target frame, mm. The desk is a reflectance texture (coarser than the
sheet's) around the sheet; past the desk's edge, and for rays that miss the plane, the camera
sees a uniform far wall. Decoys (dark polygons with 4-8 sides, discs, rings and long stripes)
lie only on the desk, at least ``decoy_gap_mm`` outside the sheet, so they never touch the
pattern. The occluder (a finger-like capsule and a palm blob) is baked into copies of both
textures and always covers part of the pattern's ink.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...patterns.layout import Disc, Layout, Polygon
from .printing import (
    Capsule,
    PrintedSheet,
    PrintSettings,
    TextureGrid,
    capsule_sdf,
    fractal_noise,
    print_layout,
    rasterise,
)

OCCLUDERS = (None, "dark", "bright")


@dataclass(frozen=True)
class SceneSettings:
    """The desk around the sheet.

    desk_reflectance: mean reflectance of the desk; ``desk_texture`` its relative rms grain.
    desk_margin_mm: how far the desk extends around the sheet; ``desk_texel_mm`` its resolution.
    wall_reflectance: what rays past the desk or missing the plane see.
    decoys: put ``n_decoys`` dark shapes on the desk (``decoy_reflectance``).
    occluder: None, ``"dark"`` (reflectance 0.06) or ``"bright"`` (0.6, skin-like).
    shading: strength in [0, 1] of a lamp's ``cos / d^2`` falloff over the plane (0 = uniform).
    """

    desk_reflectance: float = 0.3
    desk_texture: float = 0.12
    desk_margin_mm: float = 350.0
    desk_texel_mm: float = 0.4
    wall_reflectance: float = 0.5
    decoys: bool = False
    n_decoys: int = 14
    decoy_reflectance: float = 0.06
    decoy_gap_mm: float = 8.0
    occluder: str | None = None
    shading: float = 0.0

    def __post_init__(self) -> None:
        if self.occluder not in OCCLUDERS:
            raise ValueError(f"unknown occluder {self.occluder!r}; use None, 'dark' or 'bright'")


@dataclass(frozen=True)
class DeskScene:
    """A built scene.

    sheet: the printed sheet (with the occluder baked in when there is one).
    desk, desk_grid: the desk reflectance texture (float32) and its grid.
    wall: reflectance seen past the desk.
    lamp: lamp position (3,) mm in the target frame (above the plane, ``Z > 0``).
    shading: shading strength in [0, 1].
    decoys: the decoy shapes (target frame, mm); occluder: its capsules (empty when none).
    pattern_bbox: bounding box of the sheet's ink ``(xmin, ymin, xmax, ymax)`` mm.
    """

    sheet: PrintedSheet
    desk: np.ndarray
    desk_grid: TextureGrid
    wall: float
    lamp: np.ndarray
    shading: float
    decoys: tuple
    occluder: tuple[Capsule, ...]
    pattern_bbox: tuple[float, float, float, float]

    def illumination(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """Relative irradiance at plane points (mm): ``1 - s + s E/E0`` with ``E`` a point lamp's
        ``cos(theta) / d^2`` falloff and ``E0`` its value at the pattern's centre."""
        if self.shading <= 0:
            return np.ones(np.shape(X), np.float32)
        lx, ly, lz = self.lamp
        b = self.pattern_bbox
        cx, cy = 0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3])
        e0 = lz / ((cx - lx) ** 2 + (cy - ly) ** 2 + lz * lz) ** 1.5
        e = lz / ((X - lx) ** 2 + (Y - ly) ** 2 + lz * lz) ** 1.5
        return ((1 - self.shading) + self.shading * e / e0).astype(np.float32)


def ink_bbox(layout: Layout) -> tuple[float, float, float, float]:
    """Bounding box of a layout's ink shapes ``(xmin, ymin, xmax, ymax)`` mm."""
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for s in layout.shapes:
        if isinstance(s, Polygon):
            V = np.asarray(s.vertices, float)
            lo, hi = np.minimum(lo, V.min(0)), np.maximum(hi, V.max(0))
        else:
            c = np.asarray(s.centre, float)
            lo, hi = np.minimum(lo, c - s.radius), np.maximum(hi, c + s.radius)
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _decoy(rng: np.random.Generator, centre: np.ndarray) -> tuple[Polygon | Disc, float]:
    """One random decoy at ``centre`` and its bounding radius (mm)."""
    kind = rng.choice(["polygon", "polygon", "disc", "ring", "stripe"])
    if kind == "polygon":
        n = int(rng.choice([4, 5, 6, 8]))
        r = rng.uniform(20.0, 60.0)
        a = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n
        return Polygon(centre + r * np.c_[np.cos(a), np.sin(a)]), r
    if kind == "disc":
        r = rng.uniform(10.0, 45.0)
        return Disc((float(centre[0]), float(centre[1])), r), r
    if kind == "ring":
        r = rng.uniform(15.0, 50.0)
        return Disc((float(centre[0]), float(centre[1])), r, r - rng.uniform(2.0, 0.4 * r)), r
    half, w = rng.uniform(60.0, 200.0), rng.uniform(2.0, 15.0)
    a = rng.uniform(0, np.pi)
    d, n = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    V = np.array([centre - half * d - w / 2 * n, centre + half * d - w / 2 * n,
                  centre + half * d + w / 2 * n, centre - half * d + w / 2 * n])
    return Polygon(V), half


def place_decoys(bounds: tuple, page: tuple, settings: SceneSettings, rng: np.random.Generator) -> list:
    """Decoys inside the desk ``bounds`` whose bounding discs stay ``decoy_gap_mm`` outside the
    sheet rectangle ``page`` and clear of each other (rejection sampling)."""
    out, placed = [], []
    for _ in range(settings.n_decoys * 40):
        if len(out) >= settings.n_decoys:
            break
        c = rng.uniform([bounds[0] + 30, bounds[1] + 30], [bounds[2] - 30, bounds[3] - 30])
        shape, r = _decoy(rng, c)
        g = settings.decoy_gap_mm
        dx = max(page[0] - c[0], 0.0, c[0] - page[2])
        dy = max(page[1] - c[1], 0.0, c[1] - page[3])
        if np.hypot(dx, dy) < r + g or any(np.hypot(*(c - p)) < r + q + g for p, q in placed):
            continue
        out.append(shape)
        placed.append((c, r))
    return out


def make_occluder(layout: Layout, pattern_bbox: tuple, rng: np.random.Generator) -> tuple[Capsule, ...]:
    """A finger (capsule) whose tip covers a random feature point of ``layout`` (or a point a
    quarter of the way into the ink when it has none) and reaches outwards past the pattern,
    and a palm (a wide capsule) beyond it."""
    b = pattern_bbox
    c = np.array([0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3])])
    h = 0.5 * max(b[2] - b[0], b[3] - b[1])
    pts = [np.asarray(v, float).reshape(-1, 2) for v in layout.features.values()]
    pts = np.vstack(pts) if pts else np.zeros((0, 2))
    if len(pts):
        p = pts[rng.integers(len(pts))]
        a = np.arctan2(p[1] - c[1], p[0] - c[0]) if np.hypot(*(p - c)) > 1e-6 else rng.uniform(0, 2 * np.pi)
        u = np.array([np.cos(a), np.sin(a)])
        tip = p - 0.04 * h * u
    else:
        a = rng.uniform(0, 2 * np.pi)
        u = np.array([np.cos(a), np.sin(a)])
        tip = c + 0.55 * h * u
    reach = max(1.5 * h - float(np.dot(tip - c, u)), 0.4 * h)
    root = tip + reach * u
    finger = Capsule(tuple(tip), tuple(root), 0.09 * h)
    side = np.array([-u[1], u[0]]) * 0.3 * h
    palm = Capsule(tuple(root + 0.4 * h * u - side), tuple(root + 0.4 * h * u + side), 0.35 * h)
    return (finger, palm)


def _bake(texture: np.ndarray, coverage: np.ndarray, value: float) -> np.ndarray:
    return (texture + coverage * (value - texture)).astype(np.float32)


def build_scene(
    layout: Layout,
    printing: PrintSettings,
    settings: SceneSettings,
    rng: np.random.Generator,
    sheet: PrintedSheet | None = None,
) -> DeskScene:
    """Print ``layout`` (unless a ``sheet`` printed from it is given) and lay it on a desk.

    Each part (print, desk grain, decoys, occluder, lamp) draws from its own child of ``rng``,
    so switching one part on or off leaves the others unchanged."""
    r_print, r_desk, r_decoy, r_occ, r_lamp = rng.spawn(5)
    sheet = sheet if sheet is not None else print_layout(layout, printing, r_print)
    page = sheet.bounds
    m = settings.desk_margin_mm
    desk_bounds = (page[0] - m, page[1] - m, page[2] + m, page[3] + m)
    grid = TextureGrid.covering(desk_bounds, settings.desk_texel_mm)
    desk = np.full(grid.shape, settings.desk_reflectance, np.float32)
    if settings.desk_texture > 0:
        s = settings.desk_texel_mm
        grain = fractal_noise(grid.shape, r_desk, 12.0 / s, octaves=5, persistence=0.7, stretch=(8.0, 1.0))
        blotch = fractal_noise(grid.shape, r_desk, 150.0 / s, octaves=2)
        desk *= 1 + settings.desk_texture * (0.6 * grain + 0.8 * blotch)
    decoys: list = []
    if settings.decoys:
        decoys = place_decoys(desk_bounds, page, settings, r_decoy)
        desk = _bake(desk, rasterise(decoys, grid), settings.decoy_reflectance)
    pattern_bbox = ink_bbox(layout)
    occ: tuple[Capsule, ...] = ()
    if settings.occluder is not None:
        occ = make_occluder(layout, pattern_bbox, r_occ)
        value = 0.06 if settings.occluder == "dark" else 0.6
        desk = _bake(desk, rasterise(occ, grid), value)
        refl = _bake(sheet.reflectance, rasterise(occ, sheet.grid), value)
        sheet = PrintedSheet(refl, sheet.coverage, sheet.grid, sheet.bounds)
    b = pattern_bbox
    lamp = np.array([
        0.5 * (b[0] + b[2]) + r_lamp.uniform(-400, 400),
        0.5 * (b[1] + b[3]) + r_lamp.uniform(-400, 400),
        r_lamp.uniform(500, 900),
    ])
    return DeskScene(
        sheet=sheet,
        desk=np.clip(desk, 0, 1).astype(np.float32),
        desk_grid=grid,
        wall=settings.wall_reflectance,
        lamp=lamp,
        shading=settings.shading,
        decoys=tuple(decoys),
        occluder=occ,
        pattern_bbox=pattern_bbox,
    )


def occluded(scene: DeskScene, xy: np.ndarray) -> np.ndarray:
    """Whether target-frame points ``xy`` (N, 2) mm lie under the occluder (N,) bool."""
    xy = np.asarray(xy, float)
    hit = np.zeros(len(xy), bool)
    for c in scene.occluder:
        hit |= capsule_sdf(c, xy[:, 0], xy[:, 1])[0] <= 0
    return hit
