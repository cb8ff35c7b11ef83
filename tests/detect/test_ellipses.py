"""labtool.detect.ellipses on rendered circle targets: labtool's two patterns and other printed
circle targets (outlines 1-3 mm wide, filled discs and rings, any radii), against the exact
projections of the printed edges (the simulated lab's ground truth, with lens distortion)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from labtool.calib.circles import identify_intersecting
from labtool.calib.concentric import identify_concentric
from labtool.detect.ellipses import detect_ellipses
from labtool.patterns.circles import concentric_layout, intersecting_circles_layout
from labtool.patterns.layout import Disc, Layout
from labtool.sim.datasets import target_views
from labtool.sim.render import RenderSettings

TOL = {
    "filled_rms_px": 0.06,  # edge points of discs and rings vs the true edge (blur 0.7, noise 2)
    "outline_rms_px": 0.25,  # thin strokes (1-2 mm, ~2.5-5 px): the plateau is the stroke's core
    "fit_rms_px": 0.2,  # reported conic-fit residual of an edge
}
SETTINGS = RenderSettings(blur_px=0.7, noise_grey=2.0)


def _truth_curves(frame, layout):
    """Dense true image curves (20000 points) of every edge circle of ``layout``."""
    R, t = frame.truth.poses["target"]
    a = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    out = []
    for e in layout.parameters["edges"]:
        (cx, cy), r = e["centre_mm"], e["radius_mm"]
        out.append(frame.truth.camera.project(np.c_[cx + r * np.cos(a), cy + r * np.sin(a), 0 * a], R, t))
    return out


def _match(points, curves):
    """(index of the nearest true edge, RMS distance of ``points`` to it)."""
    d = [cKDTree(c).query(points)[0] for c in curves]
    k = int(np.argmin([np.median(x) for x in d]))
    return k, float(np.sqrt(np.mean(d[k] ** 2)))


def _render(layout, seed, n=1, clutter=False):
    return target_views(layout, n, seed, settings=SETTINGS, feature="contour", clutter=clutter).frames


def test_labtool_concentric_annulus_identified_and_ordered():
    layout = concentric_layout()
    for f in _render(layout, 1, n=2, clutter=True):
        det = detect_ellipses(f.image)
        assert det.ok
        pts, reason = identify_concentric(det.ellipses, layout.parameters["edges"])
        assert pts is not None, reason
        curves = _truth_curves(f, layout)
        for k, p in enumerate(pts):  # inner edge first, then outer
            j, rms = _match(p, curves)
            assert j == k and rms < TOL["filled_rms_px"]
        for e in det.ellipses[:2]:
            assert e.rms_px < TOL["fit_rms_px"] and e.coverage_deg > 350


def test_labtool_intersecting_discs_identified():
    layout = intersecting_circles_layout()
    (f,) = _render(layout, 2)
    det = detect_ellipses(f.image)
    pts, reason = identify_intersecting(det.ellipses, layout.parameters["edges"])
    assert pts is not None, reason
    curves = _truth_curves(f, layout)
    found = [_match(p, curves) for p in pts]
    assert sorted(j for j, _ in found) == [0, 1]
    assert all(rms < TOL["filled_rms_px"] for _, rms in found)
    # each disc's visible arc (about 250 degrees) is one edge; points near the crossings dropped
    crossings = f.truth.features["target/crossings"]
    for p in pts:
        assert np.linalg.norm(p[:, None] - crossings[None], axis=2).min() > 3.0


@pytest.mark.parametrize(
    ("style_layout", "n_edges"),
    [
        (lambda: concentric_layout(style="outlines", stroke_mm=1.0), 4),
        (lambda: concentric_layout(style="outlines", stroke_mm=3.0), 4),
        (lambda: intersecting_circles_layout(style="outlines", stroke_mm=2.0), 4),
    ],
    ids=["concentric-1mm", "concentric-3mm", "crossing-2mm"],
)
def test_outline_targets(style_layout, n_edges):
    layout = style_layout()
    (f,) = _render(layout, 3)
    det = detect_ellipses(f.image)
    identify = identify_concentric if layout.name == "concentric" else identify_intersecting
    pts, reason = identify(det.ellipses, layout.parameters["edges"])
    assert pts is not None and len(pts) == n_edges, reason
    curves = _truth_curves(f, layout)
    found = [_match(p, curves) for p in pts]
    order = [j for j, _ in found]
    # ordered like the layout's edges (inner, outer per circle); two equal crossing circles may
    # come in either order (the pattern is symmetric under a half turn)
    assert order == [0, 1, 2, 3] or (layout.name != "concentric" and order == [2, 3, 0, 1]), order
    assert all(rms < TOL["outline_rms_px"] for _, rms in found), found


def test_other_printed_discs_and_rings():
    """A third-party sheet: a filled disc and a ring of arbitrary radii, no labtool geometry."""
    t = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    shapes = (Disc((-45.0, 10.0), 27.0), Disc((40.0, -5.0), 33.0, 21.5))
    edges = [((-45.0, 10.0), 27.0, True), ((40.0, -5.0), 21.5, False), ((40.0, -5.0), 33.0, True)]
    feats = {"contour": np.vstack([np.c_[c[0] + r * np.cos(t), c[1] + r * np.sin(t)] for c, r, _ in edges])}
    params = {"edges": [{"centre_mm": list(c), "radius_mm": r, "dark_inside": d} for c, r, d in edges]}
    layout = Layout("other", (210.0, 297.0), (105.0, 150.0), shapes, parameters=params, features=feats)
    (f,) = _render(layout, 4, clutter=True)
    det = detect_ellipses(f.image)
    curves = _truth_curves(f, layout)
    hits = {}
    for e in det.ellipses:
        j, rms = _match(e.points, curves)
        if rms < 1.0:
            hits[j] = (rms, e.dark_inside)
    assert sorted(hits) == [0, 1, 2]
    for j, (rms, dark_inside) in hits.items():
        assert rms < TOL["filled_rms_px"] and dark_inside == edges[j][2]


def test_no_pattern_gives_a_reason():
    rng = np.random.default_rng(0)
    flat = np.full((240, 320), 128, np.uint8)
    det = detect_ellipses(flat)
    assert not det.ok and "contrast" in det.reason
    noise = rng.integers(0, 255, (240, 320)).astype(np.uint8)
    det = detect_ellipses(noise)
    assert not det.ok and det.reason
    pts, reason = identify_concentric([], concentric_layout().parameters["edges"])
    assert pts is None and "concentric" in reason
