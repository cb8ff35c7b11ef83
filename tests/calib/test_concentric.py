"""Concentric-circle calibration (Zhang & Li 3.4, spec 4): the book's simulation reproduced at
point level (protocol 0.7), degenerate inputs, and the full pipeline on rendered images.

Book Fig. 3.11/3.12: the centre is exact without noise and < 0.6 px "in most cases" at
sigma = 1.5; every calibration error is below 2 %. Spec [S] bands in TOL.
"""

from __future__ import annotations

import numpy as np
import pytest

from labtool import geometry as g
from labtool.calib.circles import CircleView
from labtool.calib.concentric import (
    calibrate_concentric_images,
    concentric_view_rows,
    linear_concentric_calibration,
)
from labtool.errors import DegenerateInputError
from labtool.patterns.circles import concentric_layout
from labtool.sim.datasets import default_camera, target_views
from labtool.sim.protocols import spec_protocol_pose
from labtool.sim.render import RenderSettings

K_TRUE = np.array([[1000.0, 2.0, 200.0], [0.0, 900.0, 100.0], [0.0, 0.0, 1.0]])
TRUE = np.array([1000.0, 900.0, 2.0, 200.0, 100.0])
SIZE = (401, 201)  # centres the normalisation on (200, 100); the protocol has no image size
TOL = {
    "exact": 1e-6,  # px, every parameter, noise-free
    "book_pct": 20.0,  # px: the book's "< 2 %" on fu ~ 1000, every parameter, sigma = 1.5
    "focal_s15": 15.0,  # px: spec 4.7, fu and fv at sigma = 1.5 under protocol 0.7
    "centre_s15": 0.7,  # px: mean per component at sigma = 1.5 (book: < 0.6 "in most cases")
    "rendered_focal_rel": 3e-3,  # the issue: refined focal within 0.3 %
    "rendered_pp_px": 1.0,  # ... and principal point within 1 px
}


def _pose(rng, tilt=None):
    R, t = spec_protocol_pose(rng, (20.0, 60.0) if tilt is None else tilt)
    return K_TRUE @ np.column_stack([R[:, 0], R[:, 1], t])


def _points(rng, H, r, n, sigma):
    a = rng.uniform(0, 2 * np.pi, n)
    uv = g.apply_homography(H, r * np.c_[np.cos(a), np.sin(a)])
    return uv + rng.normal(0, sigma, uv.shape) if sigma > 0 else uv


def _views(rng, n_views, sigma, n_points=20):
    out = []
    for i in range(n_views):
        H = _pose(rng)
        out.append(CircleView(f"v{i}", [_points(rng, H, r, n_points, sigma) for r in (1.0, 3.0)]))
    return out


def _errors(K):
    return np.abs(np.array([K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2]]) - TRUE)


def test_orthogonality_rows_have_rank_two_per_view():
    rng = np.random.default_rng(0)
    (view,) = _views(rng, 1, 0.0)
    A, _sol, _ = concentric_view_rows(view.edge_points)
    s = np.linalg.svd(A, compute_uv=False)
    assert len(A) == 40 and s[2] / s[0] < 1e-9 and s[1] / s[0] > 1e-3
    theta = np.linalg.inv(K_TRUE).T @ np.linalg.inv(K_TRUE)
    t = np.array([theta[0, 0], theta[0, 1], theta[1, 1], theta[0, 2], theta[1, 2], theta[2, 2]])
    assert np.abs(A @ t).max() / np.linalg.norm(t) < 1e-12  # (3.18) holds for the true IAC


@pytest.mark.parametrize("rows", ["orthogonality", "circular_points"])
def test_three_views_exact(rows):
    views = _views(np.random.default_rng(1), 3, 0.0)
    K, reports, _lines, _centres = linear_concentric_calibration(views, SIZE, zero_skew=False, rows=rows)
    assert _errors(K).max() < TOL["exact"]
    assert all(r.used for r in reports)


def test_book_simulation_noise_sweep():
    """Spec 4.7 / book Fig. 3.12: 50 runs x 10 views, 20 points per ellipse, all five free."""
    means = {}
    for sigma in (0.5, 1.5):
        rng = np.random.default_rng([4, round(10 * sigma)])
        errs = [
            _errors(linear_concentric_calibration(_views(rng, 10, sigma), SIZE, zero_skew=False)[0])
            for _ in range(50)
        ]
        means[sigma] = np.mean(errs, axis=0)
        print(f"sigma {sigma}: fu/fv/s/u0/v0 = {np.round(means[sigma], 2)}")
    m = means[1.5]
    assert np.all(m < TOL["book_pct"])  # the book's < 2 %, every parameter
    assert m[0] < TOL["focal_s15"] and m[1] < TOL["focal_s15"]
    assert max(m[2:]) < max(m[:2])  # s, u0, v0 below fu, fv (book)
    assert np.all(means[1.5] > 1.5 * means[0.5])  # grows with the noise


def test_centre_estimate_exact_then_grows_linearly():
    """Book Fig. 3.11 analogue: centre error per component, 200 images per level."""
    mean = {}
    for sigma in (0.0, 0.5, 1.5):
        rng = np.random.default_rng([5, round(10 * sigma)])
        e = []
        for _ in range(200):
            H = _pose(rng)
            E = [g.fit_conic(_points(rng, H, r, 20, sigma)) for r in (1.0, 3.0)]
            c = g.concentric_centre(*E).centre
            e.append(np.abs(c - g.apply_homography(H, np.zeros((1, 2)))[0]))
        mean[sigma] = np.mean(e, axis=0)
    print({k: np.round(v, 3) for k, v in mean.items()})
    assert mean[0.0].max() < 1e-9
    assert mean[1.5].max() < TOL["centre_s15"]
    assert 2.0 < mean[1.5].mean() / mean[0.5].mean() < 4.0  # about linear (3x)


def test_single_view_is_degenerate_with_advice():
    views = _views(np.random.default_rng(2), 1, 0.0)
    with pytest.raises(DegenerateInputError, match="1 usable view, need at least 3") as err:
        linear_concentric_calibration(views, SIZE, zero_skew=False)
    assert "views" in err.value.advice
    with pytest.raises(DegenerateInputError, match="need at least 2"):
        linear_concentric_calibration(views, SIZE, zero_skew=True)


def test_single_view_two_unknowns():
    """Book: with two intrinsic unknowns (centred coordinates, s = 0) one image suffices."""
    rng = np.random.default_rng(3)
    K2 = np.diag([1000.0, 900.0, 1.0])
    H = np.linalg.solve(K_TRUE, _pose(rng))  # [r1 r2 t]
    H = K2 @ H
    pts = [
        g.apply_homography(H, r * np.c_[np.cos(a), np.sin(a)])
        for r, a in ((1.0, rng.uniform(0, 7, 20)), (3.0, rng.uniform(0, 7, 20)))
    ]
    A, _, _ = concentric_view_rows(pts)
    Kc = g.K_from_iac(g.solve_iac(A, centred=True).Theta)
    assert np.allclose(np.diag(Kc)[:2], [1000.0, 900.0], atol=1e-6)


def test_equal_radii_view_is_reported():
    rng = np.random.default_rng(6)
    views = _views(rng, 4, 0.0)
    views[0] = CircleView("same", [views[0].edge_points[1], views[0].edge_points[1]])
    K, reports, *_ = linear_concentric_calibration(views, SIZE, zero_skew=False)
    assert not reports[0].used and "equal radii" in reports[0].reason
    assert _errors(K).max() < TOL["exact"]


@pytest.fixture(scope="module")
def concentric_frames():
    """10 rendered views of the printed annulus: default camera (1280x960, k1 = -0.1), tilt
    20-60 degrees, blur 0.7 px, noise 2 grey levels, cluttered background."""
    layout = concentric_layout()
    vs = target_views(layout, 10, 21, settings=RenderSettings(blur_px=0.7, noise_grey=2.0), feature="contour")
    return layout, vs


def test_rendered_concentric_calibration(concentric_frames):
    layout, vs = concentric_frames
    res = calibrate_concentric_images([f.image for f in vs.frames], [f"v{i}" for i in range(10)], layout)
    K, Kt = res.camera.K, vs.camera.K
    rel = np.abs([K[0, 0] / Kt[0, 0] - 1, K[1, 1] / Kt[1, 1] - 1])
    pp = float(np.hypot(*(K[:2, 2] - Kt[:2, 2])))
    print(
        f"concentric rendered: fx {rel[0] * 100:.4f} %, fy {rel[1] * 100:.4f} %, pp {pp:.3f} px, "
        f"k1 {res.camera.dist[0]:.4f}, rms {res.rms_px:.4f} px, linear fx {res.K_linear[0, 0]:.1f}"
    )
    assert all(v.used for v in res.views)
    assert np.all(rel < TOL["rendered_focal_rel"]) and pp < TOL["rendered_pp_px"]
    assert abs(res.camera.dist[0] - vs.camera.dist[0]) < 0.01
    assert res.rms_px < 0.1
    data = res.to_dict()
    assert data["method"] == "concentric" and len(data["views"]) == 10
    assert default_camera().image_size == tuple(data["image_size"])


def test_rendered_display_calibration():
    """The book's real experiment (3.4.4.2): the pattern shown full screen on a monitor, the
    camera moved freely. Here: an emissive 1920 x 1080 display (0.2745 mm pitch) in the sim."""
    from labtool.patterns.circles import concentric_display_image, concentric_display_layout
    from labtool.sim.display import Display
    from labtool.sim.render import render_exposures
    from labtool.sim.scene import Scene
    from labtool.sim.views import ViewSampling, random_target_pose

    px, pitch = (1920, 1080), 0.2745
    layout = concentric_display_layout(px, pitch)
    image = concentric_display_image(px, pitch)
    centre_obj = np.array([(px[0] - 1) / 2 * pitch, -(px[1] - 1) / 2 * pitch, 0.0])  # pattern centre
    cam = default_camera()
    rng = np.random.default_rng(51)
    frames = []
    for _ in range(8):
        R, t = random_target_pose(
            rng,
            cam,
            layout.features["contour"],
            layout.parameters["outer_radius_mm"],
            ViewSampling(tilt_deg=(20.0, 50.0)),
        )
        screen = Display("display", R, t - R @ centre_obj, resolution=px, pitch_mm=pitch, image=image)
        scene = Scene(objects=[screen], background=0.2)
        frames.append(render_exposures(scene, cam, np.eye(3), np.zeros(3), [RenderSettings()], rng)[0])
    res = calibrate_concentric_images([f.image for f in frames], [f"d{i}" for i in range(8)], layout)
    K, Kt = res.camera.K, cam.K
    rel = np.abs([K[0, 0] / Kt[0, 0] - 1, K[1, 1] / Kt[1, 1] - 1])
    pp = float(np.hypot(*(K[:2, 2] - Kt[:2, 2])))
    print(
        f"display: fx {rel[0] * 100:.4f} %, fy {rel[1] * 100:.4f} %, pp {pp:.3f} px, rms {res.rms_px:.4f} px"
    )
    assert all(v.used for v in res.views)
    assert np.all(rel < TOL["rendered_focal_rel"]) and pp < TOL["rendered_pp_px"]
