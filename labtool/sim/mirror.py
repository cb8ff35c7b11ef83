"""A planar annular mirror (a hard-disk platter) and the board with printed lines it lies on.

Both are :class:`~labtool.sim.scene.PlanarObject`: the plane ``z_obj = 0``, the front (the
reflecting side, the printed side) along ``+z_obj``, lengths in mm, the object frame's origin
at the mirror's (board's) centre.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .scene import PlanarObject


@dataclass
class AnnularMirror(PlanarObject):
    """A flat mirror between ``inner_radius`` and ``outer_radius`` (mm) about the object origin.

    Rays hitting the annulus are reflected (``d' = d - 2 (d . n) n``) back into the tracer from the
    hit point and return ``reflectivity`` times what they see. Rays through the hole or outside
    the rim miss the mirror and see what lies behind it. The back is not reflective (not hit).
    """

    outer_radius: float = 47.5
    inner_radius: float = 12.5
    reflectivity: float = 0.9

    def contains(self, xy: np.ndarray) -> np.ndarray:
        r2 = xy[:, 0] ** 2 + xy[:, 1] ** 2
        return (r2 <= self.outer_radius**2) & (r2 >= self.inner_radius**2)

    def reflect(self, o: np.ndarray, d: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hit points (N, 3) and reflected directions (N, 3) of the rays ``o + s d``."""
        n = self.normal_world().astype(d.dtype)
        hit = o + s[:, None].astype(d.dtype) * d
        d_ref = d - 2.0 * (d @ n)[:, None] * n
        return hit, d_ref

    def radiance(self, tracer, o, d, s, xy, depth):
        hit, d_ref = self.reflect(o, d, s)  # one-sided: the reflected ray cannot re-hit the mirror
        return self.reflectivity * tracer.trace(hit, d_ref, depth + 1)


@dataclass
class LineBoard(PlanarObject):
    """A flat board of ``size_mm = (w, h)`` centred on its origin, printed with straight lines.

    ``segments`` (K, 2, 2): the end points of each printed line (mm, object frame), drawn as
    stripes of ``line_width_mm``; ``paper`` and ``ink`` are diffuse reflectances lit by the scene.
    Use :func:`cross_segments` for two orthogonal lines and :func:`square_segments` for a square
    with its diagonals.
    """

    size_mm: tuple[float, float] = (500.0, 500.0)
    segments: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    line_width_mm: float = 2.0
    paper: float = 0.8
    ink: float = 0.06

    def contains(self, xy: np.ndarray) -> np.ndarray:
        w, h = self.size_mm
        return (np.abs(xy[:, 0]) <= w / 2) & (np.abs(xy[:, 1]) <= h / 2)

    def inked(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: the points ``xy`` (N, 2) lie on a printed line."""
        out = np.zeros(len(xy), bool)
        half = 0.5 * self.line_width_mm
        for a, b in np.asarray(self.segments, float):
            ab = b - a
            L2 = ab @ ab
            t = np.clip(((xy - a) @ ab) / L2, 0.0, 1.0)
            q = a + t[:, None] * ab
            out |= np.sum((xy - q) ** 2, axis=1) <= half * half
        return out

    def coverage(self, xy: np.ndarray, du: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """Ink coverage (N,) in [0, 1] of the sample cells centred at ``xy`` (N, 2) mm whose sides
        map to ``du``, ``dv`` (N, 2) mm: each stroke's signed distance integrated over the cell
        along its gradient (as :func:`labtool.sim.scene.layout_coverage`), so stroke positions are
        not quantised to the sub-sample grid; overlapping strokes combine by the maximum."""
        xy = np.asarray(xy, float)
        cov = np.zeros(len(xy))
        half = 0.5 * self.line_width_mm
        for a, b in np.asarray(self.segments, float):
            ab = b - a
            t = np.clip(((xy - a) @ ab) / (ab @ ab), 0.0, 1.0)
            r = xy - (a + t[:, None] * ab)
            dist = np.linalg.norm(r, axis=1)
            g = r / np.maximum(dist, 1e-12)[:, None]
            width = np.abs(np.sum(g * du, axis=1)) + np.abs(np.sum(g * dv, axis=1)) + 1e-12
            cov = np.maximum(cov, np.clip(0.5 - (dist - half) / width, 0.0, 1.0))
        return cov

    def radiance(self, tracer, o, d, s, xy, depth):
        diff = tracer.hit_differentials(d, s, self, depth)
        if diff is None:
            rho = np.where(self.inked(xy), self.ink, self.paper).astype(np.float32)
        else:  # the ink integrated over each sample's cell (anti-aliased)
            rho = (self.paper - (self.paper - self.ink) * self.coverage(xy, *diff)).astype(np.float32)
        return rho * tracer.scene.irradiance(o, d, s, self.normal_world())


def _rot(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def cross_segments(
    angle_deg: float = 25.0, offsets_mm: tuple[float, float] = (70.0, 65.0), half_length_mm: float = 60.0
) -> np.ndarray:
    """Two orthogonal, non-touching line segments beside a mirror at the origin (2, 2, 2) mm.

    The layout of spec §9.1: with ``u1`` at ``angle_deg`` to the x axis and ``u2`` at 90 degrees
    to it, line 1 runs along ``u1`` through ``offsets_mm[0] u2`` and line 2 along ``u2`` through
    ``-offsets_mm[1] u1``, each ``2 half_length_mm`` long.
    """
    R = _rot(np.radians(angle_deg))
    u1, u2 = R[:, 0], R[:, 1]
    s = half_length_mm
    p1, p2 = offsets_mm[0] * u2, -offsets_mm[1] * u1
    return np.array([[p1 - s * u1, p1 + s * u1], [p2 - s * u2, p2 + s * u2]])


def plus_segments(
    angle_deg: float = 0.0, centre_mm: tuple[float, float] = (75.0, 70.0), half_length_mm: float = 70.0
) -> np.ndarray:
    """Two orthogonal strokes crossing at their middles (a '+') beside a mirror at the origin,
    (2, 2, 2) mm: with ``u1`` at ``angle_deg`` to the x axis and ``u2`` at 90 degrees to it, the
    crossing lies at ``centre_mm[0] u1 + centre_mm[1] u2`` and each stroke runs
    ``half_length_mm`` either side of it (along ``u1``, then along ``u2``)."""
    R = _rot(np.radians(angle_deg))
    u1, u2 = R[:, 0], R[:, 1]
    c = centre_mm[0] * u1 + centre_mm[1] * u2
    s = half_length_mm
    return np.array([[c - s * u1, c + s * u1], [c - s * u2, c + s * u2]])


def square_segments(
    side_mm: float = 200.0, angle_deg: float = 0.0, gap_mm: float = 12.0, clear_radius_mm: float = 60.0
) -> np.ndarray:
    """A square of ``side_mm`` centred on the origin with its diagonals, as separate segments.

    Sides stop ``gap_mm`` short of the corners and the diagonals run from ``gap_mm`` inside the
    corners to ``clear_radius_mm`` from the centre (they pass under the mirror), so no two
    printed strokes touch. Returns (8, 2, 2) mm: 4 sides, then 2 x 2 diagonal pieces.
    """
    R = _rot(np.radians(angle_deg))
    h = side_mm / 2
    corners = np.array([[h, h], [-h, h], [-h, -h], [h, -h]]) @ R.T
    segs = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        u = (b - a) / np.linalg.norm(b - a)
        segs.append([a + gap_mm * u, b - gap_mm * u])
    for c in corners:
        u = -c / np.linalg.norm(c)
        segs.append([c + gap_mm * u, -u * clear_radius_mm])
    return np.array(segs)
