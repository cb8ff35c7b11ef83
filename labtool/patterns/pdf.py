"""PDF backend: a :class:`Layout` as a one-page vector PDF at exact scale (reportlab).

The page is ``layout.page_size_mm`` converted at 1 mm = 72/25.4 pt. Shapes are drawn in page
points directly (no ``cm`` transform besides reportlab's identity), so a path vertex ``x y m`` in
the content stream is ``(page_mm * 72 / 25.4)``. The content stream is left uncompressed so it can
be inspected (and tested), and the layout parameters are stored in the document information
(title, subject as JSON, keywords as ``key=value``).

Circles are drawn as 8 cubic Bezier arcs (radial error below 5e-6 of the radius); rings are two
such circles filled with the even-odd rule.
"""

from __future__ import annotations

import io

import numpy as np
from reportlab.pdfgen.canvas import Canvas

from .layout import Disc, Layout, Polygon
from .writers import (
    GENERATOR,
    PT_PER_MM,
    parameters_json,
    parameters_keywords,
    target_to_page,
    title,
)

_ARCS_PER_CIRCLE = 8
_FILL_EVEN_ODD = 0  # reportlab.pdfgen.canvas.FILL_EVEN_ODD


def render_pdf(layout: Layout) -> bytes:
    """Render ``layout`` to the bytes of a one-page PDF.

    Parameters
    ----------
    layout:
        Shapes and texts in the target frame (mm); page size ``layout.page_size_mm``.

    Returns
    -------
    bytes
        The PDF file; MediaBox ``[0 0 W H]`` in pt with ``W = width_mm * 72 / 25.4``.
    """
    buf = io.BytesIO()
    w_mm, h_mm = layout.page_size_mm
    canvas = Canvas(buf, pagesize=(w_mm * PT_PER_MM, h_mm * PT_PER_MM), pageCompression=0)
    canvas.setTitle(title(layout))
    canvas.setSubject(parameters_json(layout))
    canvas.setKeywords(parameters_keywords(layout))
    canvas.setCreator(GENERATOR)
    canvas.setAuthor(GENERATOR)
    canvas.setFillGray(0.0)
    for shape in layout.shapes:
        path = canvas.beginPath()
        if isinstance(shape, Polygon):
            _polygon(path, target_to_page(layout, shape.vertices) * PT_PER_MM)
        elif isinstance(shape, Disc):
            centre = target_to_page(layout, np.asarray(shape.centre))[0] * PT_PER_MM
            _circle(path, centre, shape.radius * PT_PER_MM)
            if shape.inner_radius > 0:
                _circle(path, centre, shape.inner_radius * PT_PER_MM)
        else:  # pragma: no cover - Shape is a closed union
            raise TypeError(f"unknown shape {type(shape).__name__}")
        canvas.drawPath(path, stroke=0, fill=1, fillMode=_FILL_EVEN_ODD)
    for text in layout.texts:
        x, y = target_to_page(layout, np.asarray(text.position))[0] * PT_PER_MM
        canvas.setFont("Helvetica", text.size_mm * PT_PER_MM)
        canvas.drawString(float(x), float(y), text.text)
    canvas.showPage()
    canvas.save()
    return buf.getvalue()


def _polygon(path, vertices_pt: np.ndarray) -> None:
    """Add a closed polygon, vertices (N, 2) in page pt, to a reportlab path."""
    path.moveTo(*map(float, vertices_pt[0]))
    for x, y in vertices_pt[1:]:
        path.lineTo(float(x), float(y))
    path.close()


def _circle(path, centre_pt: np.ndarray, radius_pt: float) -> None:
    """Add a closed anticlockwise circle (page pt) made of cubic Bezier arcs to a path."""
    step = 2 * np.pi / _ARCS_PER_CIRCLE
    k = 4.0 / 3.0 * np.tan(step / 4) * radius_pt  # control-point distance along the tangent
    cx, cy = map(float, centre_pt)
    path.moveTo(cx + radius_pt, cy)
    for i in range(_ARCS_PER_CIRCLE):
        a0, a1 = i * step, (i + 1) * step
        p0 = np.array([np.cos(a0), np.sin(a0)])
        p1 = np.array([np.cos(a1), np.sin(a1)])
        c0 = radius_pt * p0 + k * np.array([-p0[1], p0[0]])
        c1 = radius_pt * p1 - k * np.array([-p1[1], p1[0]])
        q = radius_pt * p1
        path.curveTo(cx + c0[0], cy + c0[1], cx + c1[0], cy + c1[1], cx + q[0], cy + q[1])
    path.close()
