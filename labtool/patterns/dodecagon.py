"""The book's regular dodecagon (Zhang & Li 3.2.1) and its extended-edge variant (Fig. 3.18)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .layout import (
    PAPER_SIZES_MM,
    Layout,
    Polygon,
    Text,
    clip_line_to_box,
    rectangle,
    segment_polygon,
)

N_SIDES = 12
DEFAULT_PHASE = np.deg2rad(15.0)  # flat top and bottom edges
SCALE_BAR_MM = 100.0


def regular_polygon_vertices(
    circumradius: float, n_sides: int = N_SIDES, phase: float = DEFAULT_PHASE
) -> np.ndarray:
    """Vertices (n, 2) of a regular polygon centred at the origin, anticlockwise.

    Vertex ``k`` lies at angle ``phase + 2 pi k / n`` on the circle of ``circumradius``.
    """
    a = phase + 2 * np.pi * np.arange(n_sides) / n_sides
    return circumradius * np.c_[np.cos(a), np.sin(a)]


def dodecagon_layout(
    circumradius_mm: float = 80.0,
    paper: str = "a4",
    *,
    extended_edges: bool = False,
    edge_width_mm: float = 0.6,
    margin_mm: float = 10.0,
) -> Layout:
    """The printable dodecagon sheet.

    A filled black regular dodecagon (flat top and bottom) in the upper part of the sheet, a
    100 mm scale bar with 10 mm ticks below it, and the parameters as margin text. With
    ``extended_edges`` (book Fig. 3.18) every side is continued past both vertices as a stroke of
    ``edge_width_mm`` up to the printable area, for line-based distortion estimation.

    Raises :class:`InputError` if the dodecagon and scale bar do not fit on ``paper``.
    """
    key = paper.lower()
    if key not in PAPER_SIZES_MM:
        raise InputError(f"unknown paper {paper!r}", advice=f"use one of {', '.join(PAPER_SIZES_MM)}")
    if circumradius_mm <= 0:
        raise InputError(f"circumradius must be positive, got {circumradius_mm} mm")
    W, H = PAPER_SIZES_MM[key]
    bottom_band = 28.0  # scale bar + text
    max_r = min((W - 2 * margin_mm) / 2, (H - 2 * margin_mm - bottom_band) / 2)
    if circumradius_mm > max_r:
        raise InputError(
            f"a dodecagon of circumradius {circumradius_mm:g} mm does not fit on {paper}",
            advice=f"use at most {max_r:.0f} mm on {paper}",
        )
    origin = (W / 2, margin_mm + bottom_band + (H - 2 * margin_mm - bottom_band) / 2)
    V = regular_polygon_vertices(circumradius_mm)
    shapes: list = [Polygon(V)]
    if extended_edges:
        box = (
            margin_mm - origin[0],
            margin_mm + bottom_band - origin[1],
            W - margin_mm - origin[0],
            H - margin_mm - origin[1],
        )
        for k in range(N_SIDES):
            p, q = V[k], V[(k + 1) % N_SIDES]
            d = (q - p) / np.linalg.norm(q - p)
            s0, s1 = clip_line_to_box(p, d, box)
            shapes.append(segment_polygon(p + s0 * d, p + s1 * d, edge_width_mm))
    # Scale bar: 100 mm x 2 mm with 10 mm ticks, centred, in the bottom band.
    y_bar = margin_mm + 14.0 - origin[1]
    x0 = -SCALE_BAR_MM / 2
    shapes.append(rectangle(x0, y_bar, x0 + SCALE_BAR_MM, y_bar + 1.0))
    for i in range(11):
        x = x0 + 10.0 * i
        tick = 4.0 if i in (0, 5, 10) else 2.5
        shapes.append(rectangle(x - 0.2, y_bar + 1.0, x + 0.2, y_bar + 1.0 + tick))
    side = 2 * circumradius_mm * np.sin(np.pi / N_SIDES)
    params = {
        "pattern": "dodecagon",
        "circumradius_mm": float(circumradius_mm),
        "side_mm": float(side),
        "paper": key,
        "extended_edges": bool(extended_edges),
    }
    line1 = (
        f"labtool dodecagon  circumradius {circumradius_mm:g} mm  side {side:.3f} mm  "
        f"{'extended edges  ' if extended_edges else ''}paper {key}"
    )
    texts = (
        Text((x0, y_bar - 5.0), "0"),
        Text((x0 + SCALE_BAR_MM - 12.0, y_bar - 5.0), "100 mm"),
        Text((-W / 2 + margin_mm, margin_mm - origin[1] + 1.0), line1, 3.0),
        Text(
            (-W / 2 + margin_mm, margin_mm - origin[1] + 5.0),
            "Print at 100 % (no fit-to-page). Check: the scale bar must measure 100 mm.",
            3.0,
        ),
    )
    return Layout(
        name="dodecagon",
        page_size_mm=(W, H),
        page_origin_mm=origin,
        shapes=tuple(shapes),
        texts=texts,
        parameters=params,
        features={"vertices": V, "scale_bar": np.array([[x0, y_bar], [x0 + SCALE_BAR_MM, y_bar]])},
    )
