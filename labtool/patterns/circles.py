"""The book's circle patterns: two intersecting circles (3.3.1) and two concentric circles (3.4.1).

Every visible *edge* of the ink is an exact circle in the target frame; those circles are what
the detector fits and the calibration models. They are listed in ``layout.parameters["edges"]``
(dicts ``{"circle", "centre_mm", "radius_mm", "dark_inside"}``) and their points are
``layout.features["edge<k>"]`` (72 points each, for the simulated lab's ground truth).

Styles:

* intersecting ``"discs"`` (default): two filled overlapping discs; the visible boundary is the
  outer arc of each circle (about 250 degrees each for the default geometry), one edge per
  circle. ``"outlines"``: two rings of ``stroke_mm`` (book Fig. 3.5); two edges per circle, at
  ``r -/+ stroke/2``, interrupted where the rings cross.
* concentric ``"annulus"`` (default): a black ring between the two radii; its inner and outer
  edges are the two circles. ``"outlines"``: two rings of ``stroke_mm``; four edges.

Coordinates: target frame, mm, origin at the pattern's centre (the midpoint of the two centres
for intersecting circles), x right and y up on the sheet (as :mod:`labtool.patterns.layout`).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .layout import PAPER_SIZES_MM, Disc, Layout, Text, rectangle

SCALE_BAR_MM = 100.0
BOTTOM_BAND_MM = 28.0
N_EDGE_POINTS = 72


def _paper(paper: str | None) -> tuple[str | None, float, float]:
    if paper is None:  # a model of the pattern only (calibration): no sheet to fit
        return None, 0.0, 0.0
    key = paper.lower()
    if key not in PAPER_SIZES_MM:
        raise InputError(f"unknown paper {paper!r}", advice=f"use one of {', '.join(PAPER_SIZES_MM)}")
    return key, *PAPER_SIZES_MM[key]


def _ring_or_disc(centre: tuple[float, float], radius: float, stroke: float | None) -> Disc:
    if stroke is None:
        return Disc(centre, radius)
    return Disc(centre, radius + stroke / 2, radius - stroke / 2)


def _edges(circles: list[tuple[tuple[float, float], float]], stroke: float | None, inner_dark: list[bool]):
    """Edge circles: per circle either the disc edge or the ring's inner and outer edges."""
    edges = []
    for i, (c, r) in enumerate(circles):
        if stroke is None:
            edges.append({"circle": i, "centre_mm": list(c), "radius_mm": r, "dark_inside": inner_dark[i]})
        else:
            edges.append(
                {"circle": i, "centre_mm": list(c), "radius_mm": r - stroke / 2, "dark_inside": False}
            )
            edges.append(
                {"circle": i, "centre_mm": list(c), "radius_mm": r + stroke / 2, "dark_inside": True}
            )
    return edges


def _concentric_shapes(R: float, r: float, style: str, stroke: float) -> tuple[list[Disc], list[dict]]:
    """Ink and edge circles of the concentric pattern (inner edge first)."""
    if style == "annulus":
        edges = [
            {"circle": 0, "centre_mm": [0.0, 0.0], "radius_mm": r, "dark_inside": False},
            {"circle": 1, "centre_mm": [0.0, 0.0], "radius_mm": R, "dark_inside": True},
        ]
        return [Disc((0.0, 0.0), R, r)], edges
    shapes = [_ring_or_disc((0.0, 0.0), r, stroke), _ring_or_disc((0.0, 0.0), R, stroke)]
    return shapes, _edges([((0.0, 0.0), r), ((0.0, 0.0), R)], stroke, [True, True])


def _edge_features(edges: list[dict]) -> dict[str, np.ndarray]:
    a = 2 * np.pi * np.arange(N_EDGE_POINTS) / N_EDGE_POINTS
    out = {}
    for k, e in enumerate(edges):
        c, r = e["centre_mm"], e["radius_mm"]
        out[f"edge{k}"] = np.c_[c[0] + r * np.cos(a), c[1] + r * np.sin(a)]
    out["contour"] = np.vstack(list(out.values()))
    return out


def _sheet(name, key, W, H, margin, half_w, half_h, shapes, params, features, line1) -> Layout:
    """Place the pattern (half extents in mm) above a 100 mm scale bar, with margin text.

    With ``key`` None (no paper) the page is made just large enough for the pattern."""
    if key is None:
        W = max(2 * half_w, SCALE_BAR_MM) + 2 * margin
        H = 2 * half_h + 2 * margin + BOTTOM_BAND_MM
    if 2 * half_w > W - 2 * margin or 2 * half_h > H - 2 * margin - BOTTOM_BAND_MM:
        fit = min((W - 2 * margin) / (2 * half_w), (H - 2 * margin - BOTTOM_BAND_MM) / (2 * half_h))
        raise InputError(
            f"the {name} pattern ({2 * half_w:g} x {2 * half_h:g} mm) does not fit on {key}",
            advice=f"scale it down by {fit:.2f} or use larger paper",
        )
    origin = (W / 2, margin + BOTTOM_BAND_MM + (H - 2 * margin - BOTTOM_BAND_MM) / 2)
    y_bar = margin + 14.0 - origin[1]
    x0 = -SCALE_BAR_MM / 2
    bar = [rectangle(x0, y_bar, x0 + SCALE_BAR_MM, y_bar + 1.0)]
    for i in range(11):
        x = x0 + 10.0 * i
        tick = 4.0 if i in (0, 5, 10) else 2.5
        bar.append(rectangle(x - 0.2, y_bar + 1.0, x + 0.2, y_bar + 1.0 + tick))
    texts = (
        Text((x0, y_bar - 5.0), "0"),
        Text((x0 + SCALE_BAR_MM - 12.0, y_bar - 5.0), "100 mm"),
        Text((-W / 2 + margin, margin - origin[1] + 1.0), line1, 3.0),
        Text(
            (-W / 2 + margin, margin - origin[1] + 5.0),
            "Print at 100 % (no fit-to-page). Check: the scale bar must measure 100 mm.",
            3.0,
        ),
    )
    features = {**features, "scale_bar": np.array([[x0, y_bar], [x0 + SCALE_BAR_MM, y_bar]])}
    params = {**params, "paper": key or "none"}
    return Layout(name, (W, H), origin, tuple(shapes) + tuple(bar), texts, params, features)


def _check_style(style: str, allowed: tuple[str, ...], stroke_mm: float) -> None:
    if style not in allowed:
        raise InputError(f"unknown style {style!r}", advice=f"use one of {', '.join(allowed)}")
    if style == "outlines" and not 0 < stroke_mm <= 10:
        raise InputError(f"the stroke width must be in (0, 10] mm, got {stroke_mm:g}")


def intersecting_circles_layout(
    radius_mm: float = 50.0,
    centre_distance_mm: float = 60.0,
    paper: str | None = "a4",
    *,
    radius2_mm: float | None = None,
    style: str = "discs",
    stroke_mm: float = 2.0,
    margin_mm: float = 10.0,
) -> Layout:
    """Two circles crossing in two real points (book 3.3.1), centres at ``(-+d/2, 0)`` mm.

    Parameters
    ----------
    radius_mm, radius2_mm: the radii of the left and right circle (``radius2_mm`` defaults to
        ``radius_mm``).
    centre_distance_mm: ``d``; the circles cross when ``|r1 - r2| < d < r1 + r2``.
    style: ``"discs"`` or ``"outlines"`` (rings of ``stroke_mm``); see the module docstring.

    ``features``: ``"centres"`` (2, 2), ``"crossings"`` (2, 2), ``"edge<k>"``, ``"contour"``.
    ``paper=None`` builds the pattern model only (a page just large enough, no fit check), as the
    calibration commands do. Raises :class:`InputError` if the circles do not cross or the
    pattern does not fit.
    """
    key, W, H = _paper(paper)
    _check_style(style, ("discs", "outlines"), stroke_mm)
    r1, r2, d = float(radius_mm), float(radius2_mm or radius_mm), float(centre_distance_mm)
    if min(r1, r2, d) <= 0:
        raise InputError("radii and centre distance must be positive")
    if not abs(r1 - r2) < d < r1 + r2:
        raise InputError(
            f"circles of radii {r1:g} and {r2:g} mm with centres {d:g} mm apart do not cross",
            advice=f"choose a centre distance between {abs(r1 - r2):g} and {r1 + r2:g} mm",
        )
    c1, c2 = (-d / 2, 0.0), (d / 2, 0.0)
    x = (d * d + r1 * r1 - r2 * r2) / (2 * d)  # crossing abscissa from c1
    y = np.sqrt(max(r1 * r1 - x * x, 0.0))
    crossings = np.array([[c1[0] + x, y], [c1[0] + x, -y]])
    stroke = stroke_mm if style == "outlines" else None
    shapes = [_ring_or_disc(c1, r1, stroke), _ring_or_disc(c2, r2, stroke)]
    edges = _edges([(c1, r1), (c2, r2)], stroke, [True, True])
    pad = stroke / 2 if stroke else 0.0
    half_w = max(d / 2 + r1, d / 2 + r2) + pad
    half_h = max(r1, r2) + pad
    params = {
        "pattern": "intersecting-circles",
        "radius_mm": r1,
        "radius2_mm": r2,
        "centre_distance_mm": d,
        "style": style,
        "stroke_mm": float(stroke_mm) if stroke else 0.0,
        "edges": edges,
    }
    features = {"centres": np.array([c1, c2]), "crossings": crossings, **_edge_features(edges)}
    line1 = (
        f"labtool intersecting circles  r {r1:g} / {r2:g} mm  centres {d:g} mm apart  {style}"
        + (f" {stroke_mm:g} mm" if stroke else "")
        + f"  paper {key or 'none'}"
    )
    return _sheet(
        "intersecting-circles", key, W, H, margin_mm, half_w, half_h, shapes, params, features, line1
    )


def concentric_layout(
    outer_radius_mm: float = 60.0,
    ratio: float = 3.0,
    paper: str | None = "a4",
    *,
    style: str = "annulus",
    stroke_mm: float = 2.0,
    margin_mm: float = 10.0,
) -> Layout:
    """Two concentric circles (book 3.4.1) of radii ``outer / ratio`` and ``outer`` mm at the origin.

    ``style``: ``"annulus"`` (a black ring between the radii) or ``"outlines"`` (two rings of
    ``stroke_mm`` centred on the radii). ``features``: ``"centre"`` (1, 2), ``"edge<k>"``
    (inner to outer), ``"contour"``. ``paper=None``: the pattern model only (no fit check).
    Raises :class:`InputError` for ``ratio <= 1.05`` (the centre is undetermined for equal
    radii), touching outlines, or a pattern that does not fit.
    """
    key, W, H = _paper(paper)
    _check_style(style, ("annulus", "outlines"), stroke_mm)
    R = float(outer_radius_mm)
    if R <= 0:
        raise InputError(f"the outer radius must be positive, got {R:g} mm")
    if not ratio > 1.05:
        raise InputError(
            f"the radius ratio must exceed 1.05, got {ratio:g}",
            advice="concentric circles of (nearly) equal radii do not determine the centre; use e.g. 3",
        )
    r = R / ratio
    if style == "outlines" and R - r <= stroke_mm * 1.5:
        raise InputError(f"outlines of {stroke_mm:g} mm at radii {r:g} and {R:g} mm nearly touch")
    shapes, edges = _concentric_shapes(R, r, style, stroke_mm)
    pad = stroke_mm / 2 if style == "outlines" else 0.0
    params = {
        "pattern": "concentric",
        "inner_radius_mm": r,
        "outer_radius_mm": R,
        "ratio": float(ratio),
        "style": style,
        "stroke_mm": float(stroke_mm) if style == "outlines" else 0.0,
        "edges": edges,
    }
    features = {"centre": np.zeros((1, 2)), **_edge_features(edges)}
    line1 = (
        f"labtool concentric circles  r {r:g} / {R:g} mm (ratio {ratio:g})  {style}  paper {key or 'none'}"
    )
    return _sheet("concentric", key, W, H, margin_mm, R + pad, R + pad, shapes, params, features, line1)


def edge_circles(layout: Layout) -> tuple[tuple[tuple[float, float], float], ...]:
    """The edge circles ``((cx, cy), r)`` mm of a circle layout, in ``parameters["edges"]`` order."""
    try:
        return tuple((tuple(e["centre_mm"]), float(e["radius_mm"])) for e in layout.parameters["edges"])
    except KeyError as exc:
        raise InputError(f"the {layout.name} layout has no circle edges") from exc


def concentric_display_layout(
    display_px: tuple[int, int],
    pixel_pitch_mm: float,
    *,
    ratio: float = 3.0,
    fill: float = 0.45,
    style: str = "annulus",
    stroke_mm: float = 2.0,
) -> Layout:
    """The concentric pattern as a full-screen display image (book 3.4.4.2: shown on a monitor).

    The "page" is the display's active area ``display_px * pixel_pitch_mm`` (width, height) with
    the pattern centred; the outer radius is ``fill`` times the smaller screen side. No scale bar
    or text: the physical scale is exact through the pixel pitch.
    """
    if not pixel_pitch_mm > 0:
        raise InputError(f"the pixel pitch must be positive, got {pixel_pitch_mm} mm")
    w, h = (int(display_px[0]), int(display_px[1]))
    if min(w, h) < 32:
        raise InputError(f"a display of {w}x{h} px is too small for the pattern")
    W, H = w * pixel_pitch_mm, h * pixel_pitch_mm
    R = fill * min(W, H)
    _check_style(style, ("annulus", "outlines"), stroke_mm)
    if not ratio > 1.05:
        raise InputError(f"the radius ratio must exceed 1.05, got {ratio:g}")
    r = R / ratio
    shapes, edges = _concentric_shapes(R, r, style, stroke_mm)
    params = {
        "pattern": "concentric",
        "inner_radius_mm": r,
        "outer_radius_mm": R,
        "ratio": float(ratio),
        "style": style,
        "display_px": [w, h],
        "pixel_pitch_mm": float(pixel_pitch_mm),
        "edges": edges,
    }
    features = {"centre": np.zeros((1, 2)), **_edge_features(edges)}
    return Layout("concentric-display", (W, H), (W / 2, H / 2), tuple(shapes), (), params, features)


def concentric_display_image(
    display_px: tuple[int, int],
    pixel_pitch_mm: float,
    *,
    ratio: float = 3.0,
    fill: float = 0.45,
    style: str = "annulus",
    stroke_mm: float = 2.0,
) -> np.ndarray:
    """The display image (H, W) ``uint8`` (black ink on white) of :func:`concentric_display_layout`,
    anti-aliased by exact area coverage, to be shown full-screen at 1:1 pixel mapping."""
    from .png import rasterise_layout

    layout = concentric_display_layout(
        display_px, pixel_pitch_mm, ratio=ratio, fill=fill, style=style, stroke_mm=stroke_mm
    )
    img = rasterise_layout(layout, dpi=25.4 / pixel_pitch_mm, with_text=False)
    w, h = display_px
    if img.shape != (h, w):  # rounding of the page size: pad or crop to the exact display
        out = np.full((h, w), 255, np.uint8)
        hh, ww = min(h, img.shape[0]), min(w, img.shape[1])
        out[:hh, :ww] = img[:hh, :ww]
        img = out
    return img
