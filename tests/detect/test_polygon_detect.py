"""Dodecagon detection against the simulated lab's ground truth."""

from __future__ import annotations

import numpy as np
import pytest
from labtest_support import match_cyclic

from labtool.detect.polygon import detect_polygon
from labtool.patterns import dodecagon_layout
from labtool.sim import FlatPolygon, RenderSettings, render
from labtool.sim.datasets import default_camera
from labtool.sim.views import target_scene

TOL = {"median_px": 0.05, "max_px": 0.2}


def test_vertex_accuracy_on_acceptance_renders(acceptance_views):
    errs = []
    for f in acceptance_views.frames:
        det = detect_polygon(f.image)
        assert det.ok, det.reason
        errs.append(match_cyclic(f.truth.features["target/vertices"], det.vertices))
    errs = np.concatenate(errs)
    print(f"vertex error: median {np.median(errs):.4f} px, max {errs.max():.4f} px")  # measured 0.010 / 0.051
    assert np.median(errs) < TOL["median_px"]
    assert errs.max() < TOL["max_px"]


def test_vertices_follow_the_target_order(acceptance_views):
    # the detector's order is the target's anticlockwise order (docs/conventions.md)
    f = acceptance_views.frames[0]
    det = detect_polygon(f.image)
    truth = f.truth.features["target/vertices"]
    forward = match_cyclic(truth, det.vertices).max()
    backward = match_cyclic(truth[::-1], det.vertices).max()
    assert forward < 0.2 < backward


def test_edge_points_lie_on_the_projected_sides(acceptance_views):
    f = acceptance_views.frames[1]
    det = detect_polygon(f.image)
    R, t = f.truth.poses["target"]
    cam = f.truth.camera
    V = acceptance_views.layout.features["vertices"]
    # back-project the edge points and measure their distance to the model sides (mm -> px)
    H = np.column_stack([R[:, 0], R[:, 1], t])
    k0 = int(np.argmin(np.linalg.norm(f.truth.features["target/vertices"] - det.vertices[0], axis=1)))
    for k, pts in enumerate(det.edge_points):
        xy = cam.rays(pts)
        X = (np.linalg.inv(H) @ xy.T).T
        X = X[:, :2] / X[:, 2:]
        a, b = V[(k + k0) % 12], V[(k + k0 + 1) % 12]
        n = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
        d_mm = (X - a) @ n
        mm_per_px = np.linalg.norm(t) / cam.fx
        assert np.sqrt(np.mean(d_mm**2)) / mm_per_px < 0.08


def _frame(extra=None, t=(0.0, 0.0, 500.0), tilt_deg=30.0, seed=0):
    cam = default_camera(size=(640, 480), f=550.0)
    a = np.deg2rad(tilt_deg)
    R = np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1.0]]) @ np.array(
        [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
    )
    scene = target_scene(dodecagon_layout(80), R, np.asarray(t), clutter_seed=seed, extra=extra)
    return render(scene, cam, np.eye(3), np.zeros(3), RenderSettings(), np.random.default_rng(seed)).image


def test_whole_pattern_found_at_small_size():
    det = detect_polygon(_frame())
    assert det.ok, det.reason


@pytest.mark.parametrize(
    ("kind", "expected"),
    [
        ("border", "cut by the image border"),
        ("occluded", "occluded"),
        ("small", "too small"),
        ("absent", "no 12-sided"),
    ],
)
def test_unusable_views_are_rejected_with_a_reason(kind, expected):
    if kind == "border":
        img = _frame(t=(240.0, 0.0, 500.0))
    elif kind == "occluded":
        # a grey card in front of part of the dodecagon (camera frame, 450 mm away)
        card = FlatPolygon(
            "card",
            np.diag([1.0, -1.0, -1.0]),
            np.array([0.0, 0.0, 450.0]),
            vertices=np.array([[20.0, -40], [120, -40], [120, 40], [20, 40]]),
        )
        img = _frame(extra=[card])
    elif kind == "small":
        img = _frame(t=(0.0, 0.0, 4000.0))
    else:
        rng = np.random.default_rng(0)
        img = np.clip(rng.normal(128, 40, (480, 640)), 0, 255).astype(np.uint8)
    det = detect_polygon(img)
    assert not det.ok
    assert expected in det.reason
