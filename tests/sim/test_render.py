"""The simulated lab's renderer against analytic expectations."""

from __future__ import annotations

import numpy as np
import pytest

from labtool.models import CameraModel
from labtool.patterns.layout import Layout, rectangle
from labtool.sim import PrintedSheet, RenderSettings, Scene, render, render_radiance
from labtool.sim.datasets import default_camera, dodecagon_views
from labtool.sim.views import ViewSampling

SMALL = ViewSampling(image_radius_px=(60.0, 90.0), margin_px=10.0)

TOL = {
    # A rendered straight edge vs its analytic position, averaged over 200 rows: each sample cell
    # integrates the ink analytically, so the edge is exact up to float32 ray precision.
    "edge_px": {4: 1e-3, 8: 1e-3},  # measured 1e-5 px (16-bit quantisation)
    "adaptive_mean": 2e-3,  # mean |adaptive - full| radiance
    "adaptive_max": 0.3 * (0.85 - 0.06),  # a few of 16 sub-samples; a missed edge would be 1.0
    "noise_rel": 0.05,  # measured noise sigma vs requested
}


def _half_plane_scene(x_edge_mm: float) -> Scene:
    """A fronto-parallel sheet 1000 mm away, ink for x < x_edge (target frame = camera frame
    rotated by 180 degrees about x so the printed side faces the camera)."""
    ink = rectangle(-500.0, -500.0, x_edge_mm, 500.0)
    layout = Layout("half", (1000.0, 1000.0), (500.0, 500.0), (ink,))
    R = np.diag([1.0, -1.0, -1.0])  # target x = camera x, target y = -camera y, normal to camera
    return Scene([PrintedSheet("target", R, np.array([0.0, 0.0, 1000.0]), layout=layout, paper=0.9, ink=0.1)])


@pytest.mark.parametrize("ss", [4, 8])
@pytest.mark.parametrize("x_px", [100.0, 100.3, 100.5, 100.77])
def test_straight_edge_at_analytic_position(x_px, ss):
    # pinhole, f = 500 px, principal point (160, 120): pixel u sees x_mm = (u - 160) * 1000 / 500
    cam = CameraModel([[500.0, 0, 160.0], [0, 500.0, 120.0], [0, 0, 1]], np.zeros(5), (320, 240))
    scene = _half_plane_scene((x_px - 160.0) * 2.0)
    img = render(
        scene,
        cam,
        np.eye(3),
        np.zeros(3),
        RenderSettings(supersample=ss, blur_px=0.7, noise_grey=0.0, bit_depth=16),
    ).image
    rows = img[20:220].astype(float)
    lo, hi = rows[:, 60:61], rows[:, 140:141]
    # For any symmetric blur, the summed coverage over pixels a..b equals b + 0.5 - x_edge.
    a, b = 80, 120
    frac = (rows[:, a : b + 1] - lo) / (hi - lo)
    x_edge = float(np.mean(b + 0.5 - frac.sum(axis=1)))
    assert abs(x_edge - x_px) < TOL["edge_px"][ss]


def test_adaptive_supersampling_matches_full():
    cam = default_camera(k1=-0.1, size=(320, 240), f=280.0)
    vs = dodecagon_views(
        1, seed=5, camera=cam, settings=RenderSettings(noise_grey=0.0), clutter=False, sampling=SMALL
    )
    scene_pose = vs.frames[0].truth.poses["target"]
    from labtool.sim.views import target_scene

    scene = target_scene(vs.layout, *scene_pose, clutter_seed=None)
    a = render_radiance(scene, cam, np.eye(3), np.zeros(3), 4, adaptive=True)
    b = render_radiance(scene, cam, np.eye(3), np.zeros(3), 4, adaptive=False)
    # Compare pixel coverages: around the dodecagon the adaptive render equals the full one (no
    # missed edge, which would show as a full ink-paper step).
    # Elsewhere strokes thinner than a pixel (the scale bar at this size) may fall between pixel
    # centres and be missed by the adaptive pass, as its docstring says.
    pa = a.reshape(240, 4, 320, 4).mean(axis=(1, 3))
    pb = b.reshape(240, 4, 320, 4).mean(axis=(1, 3))
    V = vs.frames[0].truth.features["target/vertices"]
    (x0, y0), (x1, y1) = np.floor(V.min(0)).astype(int) - 5, np.ceil(V.max(0)).astype(int) + 5
    d = np.abs(pa - pb)[y0:y1, x0:x1]
    assert d.mean() < TOL["adaptive_mean"]
    assert d.max() < TOL["adaptive_max"]


def test_noise_level_and_truth_consistency():
    cam = default_camera(k1=-0.05, size=(320, 240), f=280.0)
    vs = dodecagon_views(
        1,
        seed=1,
        camera=cam,
        settings=RenderSettings(noise_grey=3.0, blur_px=0.0),
        clutter=False,
        sampling=SMALL,
    )
    f = vs.frames[0]
    V = f.truth.features["target/vertices"]
    # the centre of the dodecagon is ink: a 5x5 patch there has the requested noise
    c = np.round(V.mean(axis=0)).astype(int)
    patch = f.image[c[1] - 2 : c[1] + 3, c[0] - 2 : c[0] + 3].astype(float)
    assert patch.mean() == pytest.approx(0.06 * 255, abs=3)
    big = f.image[c[1] - 8 : c[1] + 8, c[0] - 8 : c[0] + 8].astype(float)
    assert big.std() == pytest.approx(3.0, rel=0.25)
    # truth vertices = the model vertices projected with the truth camera and pose
    R, t = f.truth.poses["target"]
    P = np.c_[vs.layout.features["vertices"], np.zeros(12)]
    assert np.allclose(cam.project(P, R, t), V, atol=1e-9)
