"""labtool.geometry.lines: total-least-squares line fit, joins, meets, distances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labtool import geometry as g
from labtool.errors import DegenerateInputError, ShapeError

TOL = {
    "exact_px": 1e-10,  # residual of exact collinear points to the fitted line (coordinates ~1e3 px)
    "unit": 1e-14,  # a^2 + b^2 - 1
    "line_dir": 1e-12,  # |l x l_true| of unit-normal lines
    "angle_per_sigma": 0.0015,  # mean normal-angle error (rad) per px of noise, 20 points over 800 px
    "offset_per_sigma": 0.3,  # mean error of the signed distance at the centroid, per px of noise
    "invariance": 1e-9,  # rigid-motion covariance of the fit (px)
}

SETTINGS = settings(deadline=None, max_examples=50, derandomize=True, database=None)


def _same_line(l1: np.ndarray, l2: np.ndarray) -> float:
    a = l1 / np.linalg.norm(l1)
    b = l2 / np.linalg.norm(l2)
    return float(np.linalg.norm(np.cross(a, b)))


def _points_on_line(rng, n=20, angle=0.3, offset=50.0, length=800.0):
    d = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([-d[1], d[0]])
    s = rng.uniform(-length / 2, length / 2, n)
    foot = np.array([640.0, 480.0]) + offset * nrm
    return foot + s[:, None] * d, np.r_[nrm, -nrm @ foot]


# -- shapes ----------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.zeros((5, 3)), np.zeros(5), np.zeros((1, 5, 2))])
def test_fit_line_shape_guard(bad):
    with pytest.raises(ShapeError):
        g.fit_line(bad)


def test_fit_line_too_few_points():
    with pytest.raises(DegenerateInputError):
        g.fit_line(np.array([[1.0, 2.0]]))


@pytest.mark.parametrize(
    ("func", "args"),
    [
        ("normalise_line", (np.ones(2),)),  # silently returns a (2,) "line"
        ("point_line_distance", (np.ones((4, 3)), np.ones(3))),
        ("point_line_distance", (np.ones((4, 2)), np.ones(2))),
        ("line_through", (np.ones(2), np.array([1.0, 2.0]))),  # numpy's deprecated 2-D cross
        ("intersect_lines", (np.ones(4), np.ones(4))),
    ],
)
@pytest.mark.filterwarnings("ignore:Arrays of 2-dimensional vectors:DeprecationWarning")
def test_shape_guards(func, args):
    with pytest.raises(ShapeError):
        getattr(g, func)(*args)


def test_fit_line_output_shape():
    rng = np.random.default_rng(0)
    P, _ = _points_on_line(rng)
    l = g.fit_line(P)
    assert l.shape == (3,)
    assert abs(l[0] ** 2 + l[1] ** 2 - 1) < TOL["unit"]


# -- exactness -------------------------------------------------------------------------------


@pytest.mark.parametrize("angle", [0.0, 0.3, np.pi / 2, 2.0, -0.7])
@pytest.mark.parametrize("n", [2, 3, 20])
def test_fit_line_exact(angle, n):
    rng = np.random.default_rng(n)
    P, l_true = _points_on_line(rng, n=n, angle=angle)
    l = g.fit_line(P)
    assert _same_line(l, l_true) < TOL["line_dir"]
    assert np.abs(g.point_line_distance(P, l)).max() < TOL["exact_px"]


def test_fit_line_weights():
    rng = np.random.default_rng(1)
    P, l_true = _points_on_line(rng, n=10)
    P = np.vstack([P, [[0.0, 0.0]]])  # an outlier
    w = np.r_[rng.uniform(0.5, 2.0, 10), 0.0]
    assert _same_line(g.fit_line(P, weights=w), l_true) < TOL["line_dir"]
    assert _same_line(g.fit_line(P), l_true) > 1e-3  # unweighted it does pull the line


@pytest.mark.parametrize("sigma", [0.25, 0.5, 1.0, 2.0])
def test_fit_line_accuracy_vs_noise(sigma):
    rng = np.random.default_rng(7)
    ang_err, off_err = [], []
    for _ in range(200):
        P, l_true = _points_on_line(rng, angle=rng.uniform(0, np.pi))
        l = g.fit_line(P + rng.normal(0, sigma, P.shape))
        if l[:2] @ l_true[:2] < 0:
            l = -l
        cross = l[0] * l_true[1] - l[1] * l_true[0]
        ang_err.append(abs(np.arctan2(cross, l[:2] @ l_true[:2])))
        c = P.mean(axis=0)
        off_err.append(abs(c @ l[:2] + l[2]))
    assert np.mean(ang_err) < TOL["angle_per_sigma"] * sigma  # measured 0.00079 sigma
    assert np.mean(off_err) < TOL["offset_per_sigma"] * sigma  # measured 0.170 sigma


@SETTINGS
@given(
    angle=st.floats(-np.pi, np.pi),
    tx=st.floats(-2000, 2000),
    ty=st.floats(-2000, 2000),
    line_angle=st.floats(0, np.pi),
)
def test_fit_line_rigid_invariance(angle, tx, ty, line_angle):
    """fit(R P + t) is the moved line fit(P): the same distances of every point."""
    rng = np.random.default_rng(3)
    P, _ = _points_on_line(rng, angle=line_angle)
    P = P + rng.normal(0, 1.0, P.shape)
    c, s = np.cos(angle), np.sin(angle)
    Rm = np.array([[c, -s], [s, c]])
    Q = P @ Rm.T + [tx, ty]
    d1 = g.point_line_distance(P, g.fit_line(P))
    d2 = g.point_line_distance(Q, g.fit_line(Q))
    if d1 @ d2 < 0:
        d2 = -d2
    assert np.abs(d1 - d2).max() < TOL["invariance"]


# -- joins, meets, distances -----------------------------------------------------------------


def test_line_through_and_intersect_lines():
    p = np.array([3.0, -1.0, 1.0])
    q = np.array([-2.0, 5.0, 2.0])
    l = g.line_through(p, q)
    assert l.shape == (3,)
    assert abs(l @ p) < 1e-12
    assert abs(l @ q) < 1e-12
    l2 = g.line_through(p, np.array([7.0, 7.0, 1.0]))
    x = g.intersect_lines(l, l2)
    assert np.linalg.norm(np.cross(x, p)) < 1e-9  # they meet at p


def test_intersect_parallel_lines_at_infinity():
    x = g.intersect_lines(np.array([1.0, 2.0, 3.0]), np.array([2.0, 4.0, -7.0]))
    assert x[2] == 0
    assert np.array([1.0, 2.0]) @ x[:2] == pytest.approx(0.0, abs=1e-12)  # along the lines


def test_normalise_line_and_distance():
    l = np.array([3.0, 4.0, -10.0])
    ln = g.normalise_line(l)
    assert ln == pytest.approx([0.6, 0.8, -2.0])
    P = np.array([[0.0, 0.0], [6.0, 8.0], [1.2, 1.6]])
    d = g.point_line_distance(P, l)
    assert d.shape == (3,)
    assert d == pytest.approx([-2.0, 8.0, 0.0], abs=1e-12)
    assert g.point_line_distance(P, -7 * l) == pytest.approx(-d, abs=1e-12)  # sign follows l, not scale
