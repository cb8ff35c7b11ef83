"""labtool.detect.ellipses and the identify functions on the independent image model
(labtool.sim.imaging): every view of the whole pattern found, for filled and outline styles,
under a linear camera, sRGB encoding and a wider blur, at 1280x960 and at 640x480; the filled
shapes' edge points on the true projected circles; float and 12-bit input."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from scipy.spatial import cKDTree

from labtool.calib.circles import identify_intersecting, identify_intersecting_edges
from labtool.calib.concentric import identify_concentric, identify_concentric_edges
from labtool.detect.ellipses import detect_ellipses
from labtool.patterns.circles import concentric_layout, intersecting_circles_layout
from labtool.sim.datasets import default_camera
from labtool.sim.imaging import render_views

N_VIEWS = 12
FILLED_MEDIAN_PX = 0.1  # median distance of a filled shape's edge points to the true edge

LAYOUTS = {
    "concentric-annulus": lambda: concentric_layout(paper=None, style="annulus"),
    "concentric-outlines": lambda: concentric_layout(80.0, 2.0, paper=None, style="outlines"),
    "intersecting-discs": lambda: intersecting_circles_layout(60.0, 60.0, paper=None, style="discs"),
    "intersecting-outlines": lambda: intersecting_circles_layout(60.0, 60.0, paper=None, style="outlines"),
}
CAMERAS = {
    "1280": lambda: default_camera(k1=0.0),
    "640": lambda: default_camera(k1=0.0, size=(640, 480), f=550.0),
}


@lru_cache(maxsize=4)
def _frames(layout_name: str, conditions: str, camera: str = "1280", n: int = N_VIEWS):
    layout = LAYOUTS[layout_name]()
    return layout, render_views(layout, CAMERAS[camera](), n, 3, conditions)


def _truth_curves(frame, layout) -> list[np.ndarray]:
    """Dense true image curves of every edge circle of ``layout`` in ``frame``."""
    a = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    out = []
    for e in layout.parameters["edges"]:
        (cx, cy), r = e["centre_mm"], e["radius_mm"]
        xyz = np.c_[cx + r * np.cos(a), cy + r * np.sin(a), 0 * a]
        out.append(frame.camera.project(xyz, frame.R, frame.t))
    return out


def _median_errors(found, curves, symmetric: bool) -> list[float]:
    """Per layout edge, the median distance of its points to its true curve; for two equal
    crossing circles either order of the circles is right (the pattern has a half-turn symmetry)."""
    orders = [list(range(len(curves)))]
    if symmetric:
        h = len(curves) // 2
        orders.append(list(range(h, len(curves))) + list(range(h)))
    best = None
    for order in orders:
        errs = [
            float(np.median(cKDTree(curves[j]).query(e.points)[0])) for e, j in zip(found, order, strict=True)
        ]
        if best is None or max(errs) < max(best):
            best = errs
    return best


def _identify(layout_name, ellipses, edges):
    if layout_name.startswith("concentric"):
        return identify_concentric_edges(ellipses, edges)
    return identify_intersecting_edges(ellipses, edges)


def _check_all_views(layout_name: str, conditions: str, camera: str = "1280", accuracy: bool = False):
    layout, frames = _frames(layout_name, conditions, camera)
    edges = layout.parameters["edges"]
    failures, errors = [], []
    for k, f in enumerate(frames):
        det = detect_ellipses(f.image)
        found, reason = _identify(layout_name, det.ellipses, edges) if det.ok else (None, det.reason)
        if found is None:
            failures.append((k, reason))
            continue
        assert len(found) == len(edges)
        for e, spec in zip(found, edges, strict=True):
            assert e.dark_inside == spec["dark_inside"]
            assert len(e.sigma) == len(e.points)
        errs = _median_errors(found, _truth_curves(f, layout), layout_name.startswith("intersecting"))
        errors.append(max(errs))
        # a wrong match would be pixels off; outlines' edges come from the stroke centre line
        assert max(errs) < 0.5, (k, errs)
    assert not failures, failures
    if accuracy:
        # per view the worst edge's median distance; sRGB is linearised by a fitted exponent,
        # which the largest views under-estimate (1.86 for 2.2): up to 0.105 px there
        assert np.median(errors) < FILLED_MEDIAN_PX / 2 and np.max(errors) < 1.25 * FILLED_MEDIAN_PX, errors


@pytest.mark.parametrize("conditions", ["linear", "srgb", "blur1.5"])
@pytest.mark.parametrize("layout_name", list(LAYOUTS))
def test_every_view_identified_1280(layout_name, conditions):
    filled = not layout_name.endswith("outlines")
    _check_all_views(layout_name, conditions, accuracy=filled and conditions in ("linear", "srgb"))


@pytest.mark.parametrize("layout_name", list(LAYOUTS))
def test_every_view_identified_640(layout_name):
    _check_all_views(layout_name, "linear", camera="640")


@pytest.mark.parametrize("conditions", ["float", "bit12"])
def test_float_and_12_bit_input(conditions):
    layout, frames = _frames("concentric-annulus", conditions, n=3)
    edges = layout.parameters["edges"]
    for f in frames:
        assert f.image.dtype != np.uint8
        det = detect_ellipses(f.image)
        assert det.ok, det.reason
        pts, reason = identify_concentric(det.ellipses, edges)
        assert pts is not None, reason
        errs = _median_errors(
            identify_concentric_edges(det.ellipses, edges)[0], _truth_curves(f, layout), False
        )
        assert max(errs) < FILLED_MEDIAN_PX, errs


def test_style_found_from_the_image():
    """Discs printed where the layout says outlines (same radii): found, each outline edge on
    the image of its circle (the disc edge moved by half the stroke in the rectified plane)."""
    _, frames = _frames("intersecting-discs", "linear", n=2)
    outlines = intersecting_circles_layout(60.0, 60.0, paper=None, style="outlines")
    for f in frames:
        det = detect_ellipses(f.image)
        found, reason = identify_intersecting_edges(det.ellipses, outlines.parameters["edges"])
        assert found is not None, reason
        errs = _median_errors(found, _truth_curves(f, outlines), True)
        assert max(errs) < 0.1, errs
        pts, _ = identify_intersecting(det.ellipses, outlines.parameters["edges"])
        assert len(pts) == 4


def test_strokes_reported_with_their_centre_line():
    _, frames = _frames("concentric-outlines", "linear", n=1)
    det = detect_ellipses(frames[0].image)
    strokes = [e for e in det.ellipses if e.is_stroke]
    assert len(strokes) == 2
    assert all(e.dark_inside and e.stroke_px > 0 and np.all(np.isnan(e.sigma)) for e in strokes)
    centres = _truth_curves(frames[0], concentric_layout(80.0, 2.0, paper=None, style="annulus"))
    # the annulus layout's edges are the outlines' nominal radii (40 and 80 mm)
    for s in strokes:
        d = min(float(np.median(cKDTree(c).query(s.points)[0])) for c in centres)
        assert d < 0.1


def test_occluded_reason_is_not_the_border():
    layout, frames = _frames("concentric-annulus", "occluded", n=N_VIEWS)
    edges = layout.parameters["edges"]
    for f in frames:
        hidden = any(np.any(v) for v in f.occluded.values())
        det = detect_ellipses(f.image)
        pts, reason = identify_concentric(det.ellipses, edges) if det.ok else (None, det.reason)
        if pts is None and f.in_image and hidden:
            assert "border" not in reason and "too small" not in reason, reason
