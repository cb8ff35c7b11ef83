"""Lens-model choice by held-out views (labtool.calib.model_selection) and the block
Levenberg-Marquardt solver (labtool.calib.lm), on exact synthetic features."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from labtool.calib.lm import BlockJacobian, levenberg_marquardt
from labtool.calib.model_selection import camera_for_model
from labtool.calib.polygon import calibrate_polygon
from labtool.calib.refine import RefineOptions
from labtool.calib.views import PolygonView
from labtool.models.camera import CameraModel, distort_normalised
from labtool.patterns.dodecagon import regular_polygon_vertices
from labtool.sim.protocols import spec_protocol_pose

SIZE = (1280, 960)
K = np.array([[1100.0, 0.0, 643.7], [0.0, 1102.2, 477.7], [0.0, 0.0, 1.0]])
RADIUS = 80.0


def _project(dist, R, t, XY):
    Xc = XY[:, :1] * R[:, 0] + XY[:, 1:2] * R[:, 1] + t
    xy = distort_normalised(Xc[:, :2] / Xc[:, 2:3], np.asarray(dist, float))
    return xy @ K[:2, :2].T + K[:2, 2]


def _views(dist, seed, n_views=12, sigma=0.03):
    """Dodecagon views (vertices and 40 edge points per side) seen through ``dist``."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n_views:
        R, _ = spec_protocol_pose(rng, (15.0, 60.0))
        u, v = rng.uniform(0.2, 0.8) * SIZE[0], rng.uniform(0.2, 0.8) * SIZE[1]
        t = rng.uniform(450, 800) * np.linalg.solve(K, [u, v, 1.0])
        V = regular_polygon_vertices(RADIUS, 12, 0.0)
        uv = _project(dist, R, t, V)
        if R[:, 2] @ t > 0 or not np.all((uv > 5) & (uv < np.array(SIZE) - 6)):
            continue
        s = np.linspace(0.08, 0.92, 40)[:, None]
        edges = [
            _project(dist, R, t, V[k] + s * (V[(k + 1) % 12] - V[k])) + sigma * rng.standard_normal((40, 2))
            for k in range(12)
        ]
        out.append(PolygonView(f"v{len(out)}", uv + sigma * rng.standard_normal(uv.shape), edges))
    return out


@pytest.mark.parametrize(
    ("dist", "expected"),
    [
        ([-0.12, 0.0, 0.0, 0.0, 0.0], "k1"),
        ([-0.12, 0.08, 0.0, 0.0, 0.0], "k1k2"),
        ([-0.12, 0.0, 2e-3, -1.5e-3, 0.0], "k1k2p1p2"),
    ],
    ids=["radial-k1", "radial-k1k2", "tangential"],
)
def test_auto_chooses_the_lens_model_the_data_need(dist, expected):
    res = calibrate_polygon(_views(dist, seed=4), SIZE, circumradius_mm=RADIUS)
    print(res.lens_model)
    assert res.lens_model["model"] == expected
    assert set(res.lens_model["held_out_rms_px"]) >= {"k1", "k1k2"}
    # the chosen model's K is unbiased: within 4 of its reported standard deviations
    err = res.camera.K[[0, 1, 0, 1], [0, 1, 2, 2]] - K[[0, 1, 0, 1], [0, 1, 2, 2]]
    std = np.array([res.std[k] for k in ("fx", "fy", "cx", "cy")])
    assert np.all(np.abs(err) < 4 * std), (err, std)


def test_an_operator_model_is_used_as_given():
    res = calibrate_polygon(
        _views([-0.12, 0, 0, 0, 0], seed=5), SIZE, circumradius_mm=RADIUS,
        options=RefineOptions(dist_model="k1k2p1p2"),
    )
    assert res.lens_model["model"] == "k1k2p1p2"
    assert {"p1", "p2"} <= set(res.std)


def test_terms_outside_the_model_start_at_zero():
    cam = CameraModel(K, [-0.1, 0.05, 1e-3, 2e-3, 0.01], SIZE)
    np.testing.assert_array_equal(camera_for_model(cam, "k1").dist, [-0.1, 0, 0, 0, 0])
    np.testing.assert_array_equal(camera_for_model(cam, "k1k2p1p2").dist, [-0.1, 0.05, 1e-3, 2e-3, 0])


def _block_problem(seed):
    """Per-view offsets plus a shared scale: r = a * x_v * s_i + b_v - y_i (robust to outliers)."""
    rng = np.random.default_rng(seed)
    n_views, m = 5, 40
    a_true, b_true = 1.7, rng.normal(size=n_views)
    s = rng.uniform(0.5, 2.0, (n_views, m))
    y = a_true * s + b_true[:, None] + 0.01 * rng.standard_normal((n_views, m))
    y[0, :3] += 5.0  # outliers
    vi = np.repeat(np.arange(n_views), m)

    def fun(x):
        return (x[0] * s + x[1:, None] - y).ravel()

    def jac(x):
        return BlockJacobian(s.ravel()[:, None], np.ones((n_views * m, 1)), vi)

    return fun, jac, np.r_[1.0, np.zeros(n_views)], n_views


@pytest.mark.parametrize("loss", ["linear", "huber", "cauchy"])
def test_levenberg_marquardt_matches_scipy(loss):
    fun, jac, x0, n_views = _block_problem(3)
    ours = levenberg_marquardt(fun, jac, x0, n_views, loss=loss, f_scale=0.05)
    ref = least_squares(fun, x0, loss=loss, f_scale=0.05, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    np.testing.assert_allclose(ours.x, ref.x, atol=1e-6)
    if loss != "linear":  # the robust losses ignore the outliers
        assert abs(ours.x[0] - 1.7) < 0.01
