"""Intersecting-circle calibration (Zhang & Li 3.3, spec 3): point-level checks of protocol 0.7
(circles of radius 2.5 at (-1.5, 0) and (1.5, 0)), degenerate inputs, the shared refinement and
pose initialisation, and the full pipeline on rendered images. Spec [S] bands in TOL."""

from __future__ import annotations

import numpy as np
import pytest

from labtool import geometry as g
from labtool.calib.circles import (
    CircleView,
    calibrate_intersecting_images,
    intersecting_circular_points,
    linear_intersecting_calibration,
    pose_from_circles,
    rectified_radii,
)
from labtool.calib.refine import PlanarTarget, TargetObservation, refine_planar
from labtool.errors import DegenerateInputError
from labtool.models.camera import CameraModel
from labtool.patterns.circles import edge_circles, intersecting_circles_layout
from labtool.sim.datasets import target_views
from labtool.sim.protocols import spec_protocol_pose
from labtool.sim.render import RenderSettings

K_TRUE = np.array([[1000.0, 2.0, 200.0], [0.0, 900.0, 100.0], [0.0, 0.0, 1.0]])
TRUE = np.array([1000.0, 900.0, 2.0, 200.0, 100.0])
SIZE = (401, 201)
CIRCLES = (((-1.5, 0.0), 2.5), ((1.5, 0.0), 2.5))
TOL = {
    "exact": 1e-6,  # px, noise-free, every parameter
    "s15_20pts": 25.0,  # spec 3.6: sigma = 1.5, 20 points per ellipse, every parameter
    "s15_100pts": 10.0,  # ... 100 points per ellipse
    "rendered_focal_rel": 3e-3,  # the issue: refined focal within 0.3 %
    "rendered_pp_px": 1.0,  # ... and principal point within 1 px
}


def _pose(rng):
    return spec_protocol_pose(rng)


def _points(rng, R, t, c, r, n, sigma, K=K_TRUE):
    a = rng.uniform(0, 2 * np.pi, n)
    H = K @ np.column_stack([R[:, 0], R[:, 1], t])
    uv = g.apply_homography(H, np.c_[c[0] + r * np.cos(a), c[1] + r * np.sin(a)])
    return uv + rng.normal(0, sigma, uv.shape) if sigma > 0 else uv


def _views(rng, n, sigma, n_points=20, circles=CIRCLES):
    out = []
    for i in range(n):
        R, t = _pose(rng)
        out.append(CircleView(f"v{i}", [_points(rng, R, t, c, r, n_points, sigma) for c, r in circles]))
    return out


def _errors(K):
    return np.abs(np.array([K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2]]) - TRUE)


@pytest.mark.parametrize("solver", ["pencil", "quartic"])
def test_three_views_exact(solver):
    views = _views(np.random.default_rng(0), 3, 0.0)
    K, _reports, _lines = linear_intersecting_calibration(views, SIZE, zero_skew=False, solver=solver)
    assert _errors(K).max() < TOL["exact"]


def test_circular_points_and_crossings_noise_free():
    rng = np.random.default_rng(1)
    R, t = _pose(rng)
    H = K_TRUE @ np.column_stack([R[:, 0], R[:, 1], t])
    E = [g.fit_conic(_points(rng, R, t, c, r, 30, 0.0)) for c, r in CIRCLES]
    for solver in ("pencil", "quartic"):
        cp = intersecting_circular_points(*E, solver=solver)
        mJ = H @ np.array([1, 1j, 0])
        err = min(
            np.linalg.norm(np.cross(cp.m_J, mJ / np.linalg.norm(mJ))),
            np.linalg.norm(np.cross(cp.m_J, mJ.conj() / np.linalg.norm(mJ))),
        )
        assert err < 1e-8
        truth = g.apply_homography(H, np.array([[0.0, 2.0], [0.0, -2.0]]))
        d = np.linalg.norm(cp.crossings[:, None] - truth[None], axis=2).min(axis=1)
        assert d.max() < 1e-6
    # the rectified radii are equal (both circles 2.5)
    r = rectified_radii(E, cp.m_J)
    assert abs(r[0] / r[1] - 1) < 1e-9


def test_noise_sweep_and_more_points_help():
    """Spec 3.6: 50 runs x 10 views at sigma = 1.5; pencil and quartic give similar errors."""
    mean = {}
    for n_points in (20, 100):
        for solver in ("pencil", "quartic"):
            rng = np.random.default_rng([7, n_points])
            errs = [
                _errors(
                    linear_intersecting_calibration(
                        _views(rng, 10, 1.5, n_points), SIZE, zero_skew=False, solver=solver
                    )[0]
                )
                for _ in range(50)
            ]
            mean[n_points, solver] = np.mean(errs, axis=0)
            print(f"{n_points} points, {solver}: fu/fv/s/u0/v0 = {np.round(mean[n_points, solver], 2)}")
    assert np.all(mean[20, "pencil"] < TOL["s15_20pts"])
    assert np.all(mean[100, "pencil"] < TOL["s15_100pts"])
    assert np.all(mean[100, "pencil"] < mean[20, "pencil"])
    for n in (20, 100):  # same data, the two solvers agree to a fraction of the noise effect
        assert np.all(np.abs(mean[n, "pencil"] - mean[n, "quartic"]) < 0.2 * mean[n, "pencil"] + 0.2)


@pytest.mark.parametrize(
    ("circles", "match"),
    [
        ((((0.0, 0.0), 1.0), ((0.0, 0.0), 3.0)), "do not cross"),  # concentric
        ((((-3.0, 0.0), 1.0), ((3.0, 0.0), 1.0)), "do not cross"),  # separate
        ((((0.0, 0.0), 3.0), ((0.5, 0.0), 1.0)), "do not cross"),  # nested
    ],
)
def test_non_intersecting_circles_raise_with_advice(circles, match):
    rng = np.random.default_rng(2)
    R, t = _pose(rng)
    E = [g.fit_conic(_points(rng, R, t, c, r, 30, 0.0)) for c, r in circles]
    for solver in ("pencil", "quartic"):
        with pytest.raises(DegenerateInputError, match=match) as err:
            intersecting_circular_points(*E, solver=solver)
        assert err.value.advice
    # a calibration whose views all show such circles fails with the reasons
    views = _views(rng, 4, 0.0, circles=circles)
    with pytest.raises(DegenerateInputError, match="0 usable views"):
        linear_intersecting_calibration(views, SIZE)


def test_four_real_roots_raise():
    E1 = np.diag([1.0, 4.0, -4.0])  # x^2/4 + y^2 = 1
    E2 = np.diag([4.0, 1.0, -4.0])  # x^2 + y^2/4 = 1: four real crossings
    with pytest.raises(DegenerateInputError, match="four real"):
        intersecting_circular_points(E1, E2)


def test_pose_from_circles_and_refinement_with_distortion():
    """Pose initialisation is close; the refinement with circle sides recovers K, k1 and poses."""
    rng = np.random.default_rng(3)
    K = np.array([[1100.0, 0.0, 640.0], [0.0, 1100.0, 480.0], [0.0, 0.0, 1.0]])
    cam = CameraModel(K, [-0.1, 0, 0, 0, 0], (1280, 960))
    circles = (((-30.0, 0.0), 50.0), ((30.0, 0.0), 50.0))
    poses, obs = [], []
    for _ in range(6):
        R, t = _pose(rng)
        t = t * 50.0  # pattern units of 20 mm: circles 50 mm at 400-600 mm
        a = np.linspace(0, 2 * np.pi, 200, endpoint=False)
        pts = [
            cam.project(np.c_[c[0] + r * np.cos(a), c[1] + r * np.sin(a), 0 * a], R, t)
            + rng.normal(0, 0.05, (200, 2))
            for c, r in circles
        ]
        l = np.linalg.inv(K @ np.column_stack([R[:, 0], R[:, 1], t])).T @ [0, 0, 1]
        R0, t0 = pose_from_circles(K, l, [g.fit_conic(p) for p in pts], pts, circles)
        assert np.degrees(np.arccos(np.clip((np.trace(R0.T @ R) - 1) / 2, -1, 1))) < 5
        assert np.linalg.norm(t0 - t) < 0.05 * np.linalg.norm(t)
        poses.append((R0, t0))
        obs.append(TargetObservation(np.zeros((0, 2)), [], pts))
    target = PlanarTarget(np.zeros((0, 2)), (), circles)
    res = refine_planar(CameraModel(K * [[1.02], [0.99], [1]], np.zeros(5), (1280, 960)), poses, target, obs)
    assert abs(res.camera.fx / 1100 - 1) < 1e-3 and abs(res.camera.dist[0] + 0.1) < 0.005
    assert res.rms_px < 0.07


@pytest.fixture(scope="module")
def circle_frames():
    """10 rendered views of the printed crossing discs: default camera (1280x960, k1 = -0.1),
    tilt 20-60 degrees, blur 0.7 px, noise 2 grey levels, cluttered background."""
    layout = intersecting_circles_layout()
    vs = target_views(layout, 10, 31, settings=RenderSettings(blur_px=0.7, noise_grey=2.0), feature="contour")
    return layout, vs


def test_rendered_intersecting_calibration(circle_frames):
    layout, vs = circle_frames
    res = calibrate_intersecting_images([f.image for f in vs.frames], [f"v{i}" for i in range(10)], layout)
    K, Kt = res.camera.K, vs.camera.K
    rel = np.abs([K[0, 0] / Kt[0, 0] - 1, K[1, 1] / Kt[1, 1] - 1])
    pp = float(np.hypot(*(K[:2, 2] - Kt[:2, 2])))
    print(
        f"intersecting rendered: fx {rel[0] * 100:.4f} %, fy {rel[1] * 100:.4f} %, pp {pp:.3f} px, "
        f"k1 {res.camera.dist[0]:.4f}, rms {res.rms_px:.4f} px, linear fx {res.K_linear[0, 0]:.1f}"
    )
    assert all(v.used for v in res.views)
    assert np.all(rel < TOL["rendered_focal_rel"]) and pp < TOL["rendered_pp_px"]
    assert abs(res.camera.dist[0] - vs.camera.dist[0]) < 0.01
    assert res.rms_px < 0.1
    # the poses: plane normal and centre position (the pattern is symmetric under a half turn)
    for (R, t), f in zip(res.poses, vs.frames, strict=True):
        Rt, tt = f.truth.poses["target"]
        assert np.degrees(np.arccos(np.clip(R[:, 2] @ Rt[:, 2], -1, 1))) < 0.2
        assert np.linalg.norm(t - tt) < 0.003 * np.linalg.norm(tt)
    assert edge_circles(layout)[0][1] == 50.0
