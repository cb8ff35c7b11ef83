"""SVG backend: a :class:`Layout` as an SVG document at exact scale.

The root element has ``width``/``height`` in mm and ``viewBox="0 0 W H"``, so one user unit is one
millimetre. SVG's y axis runs down, so a page point ``(x, y)`` (mm from the bottom-left, y up) is
written at ``(x, H - y)``. Coordinates are written with 4 decimals (0.1 um).

Structure: a white ``<rect>`` for the sheet, then ``<g id="ink">`` holding one ``<polygon>``,
``<circle>`` (disc) or stroked ``<circle>`` (ring: stroke width ``radius - inner_radius`` centred
on the mean radius, which covers exactly the annulus) per shape in layout order, then
``<g id="text">``. The parameters are in ``<desc>`` (``key=value``) and ``<metadata>`` (JSON).
"""

from __future__ import annotations

from xml.sax.saxutils import escape

import numpy as np

from .layout import Disc, Layout, Polygon
from .writers import GENERATOR, parameters_json, parameters_keywords, target_to_page, title

SVG_NS = "http://www.w3.org/2000/svg"


def render_svg(layout: Layout) -> str:
    """Render ``layout`` to the text of an SVG document (mm user units, y flipped).

    Parameters
    ----------
    layout:
        Shapes and texts in the target frame (mm); page size ``layout.page_size_mm``.

    Returns
    -------
    str
        The SVG document, UTF-8 XML.
    """
    w, h = layout.page_size_mm
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="{SVG_NS}" version="1.1" width="{_f(w)}mm" height="{_f(h)}mm" '
        f'viewBox="0 0 {_f(w)} {_f(h)}">',
        f"  <title>{escape(title(layout))}</title>",
        f"  <desc>{escape('; '.join(parameters_keywords(layout)))}; generator={GENERATOR}</desc>",
        f'  <metadata id="labtool-parameters">{escape(parameters_json(layout))}</metadata>',
        f'  <rect id="sheet" x="0" y="0" width="{_f(w)}" height="{_f(h)}" fill="#ffffff"/>',
        '  <g id="ink" fill="#000000" stroke="none">',
    ]
    for shape in layout.shapes:
        if isinstance(shape, Polygon):
            pts = _svg_xy(layout, shape.vertices)
            points = " ".join(f"{_f(x)},{_f(y)}" for x, y in pts)
            lines.append(f'    <polygon points="{points}"/>')
        elif isinstance(shape, Disc):
            cx, cy = _svg_xy(layout, np.asarray(shape.centre))[0]
            if shape.inner_radius > 0:
                r_mid = (shape.radius + shape.inner_radius) / 2
                width = shape.radius - shape.inner_radius
                lines.append(
                    f'    <circle cx="{_f(cx)}" cy="{_f(cy)}" r="{_f(r_mid)}" fill="none" '
                    f'stroke="#000000" stroke-width="{_f(width)}"/>'
                )
            else:
                lines.append(f'    <circle cx="{_f(cx)}" cy="{_f(cy)}" r="{_f(shape.radius)}"/>')
        else:  # pragma: no cover - Shape is a closed union
            raise TypeError(f"unknown shape {type(shape).__name__}")
    lines.append("  </g>")
    lines.append('  <g id="text" fill="#000000" font-family="Helvetica, Arial, sans-serif">')
    for text in layout.texts:
        x, y = _svg_xy(layout, np.asarray(text.position))[0]
        lines.append(
            f'    <text x="{_f(x)}" y="{_f(y)}" font-size="{_f(text.size_mm)}" '
            f'xml:space="preserve">{escape(text.text)}</text>'
        )
    lines.append("  </g>")
    lines.append("</svg>")
    return "\n".join(lines) + "\n"


def _svg_xy(layout: Layout, points: np.ndarray) -> np.ndarray:
    """Target-frame points (N, 2) mm to SVG user coordinates (N, 2) mm, y down from the top."""
    page = target_to_page(layout, points)
    return np.c_[page[:, 0], layout.page_size_mm[1] - page[:, 1]]


def _f(value: float) -> str:
    """A number with 4 decimals and no trailing zeros (``"-0"`` written as ``"0"``)."""
    text = f"{float(value):.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text
