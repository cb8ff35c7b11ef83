"""Printed-pattern layouts: the shapes on a sheet, in millimetres.

A :class:`Layout` is pure data shared by the pattern writers (PDF, SVG, PNG) and by the simulated
lab, which renders the very same shapes, so what is printed is what is simulated.

Coordinates: the **target frame**, origin at the pattern's centre (e.g. the dodecagon's centre),
x to the right and y up on the printed sheet, in mm; ``Z = 0`` is the sheet and the printed side
faces ``+Z``. ``page_origin`` places the target-frame origin on the page, whose own origin is its
bottom-left corner (PDF convention).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

PAPER_SIZES_MM: dict[str, tuple[float, float]] = {
    "a4": (210.0, 297.0),
    "letter": (215.9, 279.4),
    "a3": (297.0, 420.0),
}


@dataclass(frozen=True)
class Polygon:
    """A filled convex polygon; ``vertices`` (N, 2) mm in the target frame, anticlockwise."""

    vertices: np.ndarray


@dataclass(frozen=True)
class Disc:
    """A filled disc (``inner_radius = 0``) or ring between ``inner_radius`` and ``radius`` (mm)."""

    centre: tuple[float, float]
    radius: float
    inner_radius: float = 0.0


@dataclass(frozen=True)
class Text:
    """A line of text for the margin (printed; not rendered by the simulated lab)."""

    position: tuple[float, float]
    text: str
    size_mm: float = 3.5


Shape = Polygon | Disc


@dataclass(frozen=True)
class Layout:
    """A printable sheet: ink shapes (black on white), margin text and the page geometry.

    Attributes
    ----------
    name: pattern kind, e.g. ``"dodecagon"``.
    page_size_mm: ``(width, height)`` of the sheet.
    page_origin_mm: where the target-frame origin lies on the page (from its bottom-left).
    shapes: ink, in the target frame.
    texts: margin annotations, in the target frame.
    parameters: what the pattern was made with (written in the margin and in reports).
    features: named exact feature positions in the target frame, e.g. ``"vertices"`` (12, 2).
    """

    name: str
    page_size_mm: tuple[float, float]
    page_origin_mm: tuple[float, float]
    shapes: tuple[Shape, ...]
    texts: tuple[Text, ...] = ()
    parameters: dict = field(default_factory=dict)
    features: dict = field(default_factory=dict)

    def page_bounds(self) -> tuple[float, float, float, float]:
        """Sheet rectangle ``(xmin, ymin, xmax, ymax)`` in the target frame, mm."""
        ox, oy = self.page_origin_mm
        w, h = self.page_size_mm
        return (-ox, -oy, w - ox, h - oy)


def segment_polygon(p: np.ndarray, q: np.ndarray, width: float) -> Polygon:
    """A straight stroke from ``p`` to ``q`` of ``width`` mm as a filled rectangle (butt caps)."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    d = (q - p) / np.linalg.norm(q - p)
    n = np.array([-d[1], d[0]]) * (width / 2)
    return Polygon(np.array([p - n, q - n, q + n, p + n]))


def rectangle(x0: float, y0: float, x1: float, y1: float) -> Polygon:
    """Axis-aligned filled rectangle, anticlockwise."""
    return Polygon(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float))


def clip_line_to_box(
    p: np.ndarray, d: np.ndarray, box: tuple[float, float, float, float]
) -> tuple[float, float]:
    """Parameter interval ``[s0, s1]`` of the line ``p + s d`` inside ``box`` (Liang-Barsky)."""
    s0, s1 = -np.inf, np.inf
    for axis, (lo, hi) in enumerate(((box[0], box[2]), (box[1], box[3]))):
        if abs(d[axis]) < 1e-15:
            if not lo <= p[axis] <= hi:
                return (0.0, 0.0)
            continue
        a, b = (lo - p[axis]) / d[axis], (hi - p[axis]) / d[axis]
        s0, s1 = max(s0, min(a, b)), min(s1, max(a, b))
    return (s0, s1) if s1 > s0 else (0.0, 0.0)
