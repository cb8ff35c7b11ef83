"""labtool.geometry.vanishing: vanishing points of imaged parallels and the vanishing line
(book 3.2.2, spec 2.3 steps 2-3)."""

from __future__ import annotations

import numpy as np
import pytest

from labtool import geometry as g
from labtool.errors import DegenerateInputError, ShapeError

TOL = {
    "direction": 1e-12,  # |x x x_true| of unit 3-vectors, noise-free
    "unit": 1e-14,  # | ||x|| - 1 |
    "line_angle_deg_per_sigma": 0.6,  # mean angle (deg) between the line normals per px of noise
    "line_dist_rel_per_sigma": 0.012,  # mean relative error of the line's distance from the origin
}

K = np.array([[1000, 2, 200], [0, 900, 100], [0, 0, 1.0]])


def _plane_homography(rng) -> np.ndarray:
    th, ph = np.radians(rng.uniform(20, 60)), rng.uniform(0, 2 * np.pi)
    C = rng.uniform(8, 12) * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    R, t = g.look_at(C, np.r_[rng.uniform(-1, 1, 2), 0.0], rng.uniform(0, 2 * np.pi))
    return K @ np.c_[R[:, 0], R[:, 1], t]


def _imaged_parallels(H, angle, offsets=(-2.0, 1.5)):
    """Images ``H^-T l`` of pattern lines with direction ``angle`` at the given offsets."""
    n = np.array([-np.sin(angle), np.cos(angle)])
    Hit = np.linalg.inv(H).T
    return [Hit @ np.r_[n, -o] for o in offsets]


def _dir_err(a, b) -> float:
    return float(np.linalg.norm(np.cross(g.unit(a), g.unit(b))))


# -- shapes and errors ----------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.zeros((4, 2)), np.zeros(3), np.zeros((2, 4, 3))])
def test_vanishing_line_shape_guard(bad):
    with pytest.raises(ShapeError):
        g.vanishing_line(bad)


def test_vanishing_line_too_few_points():
    with pytest.raises(DegenerateInputError):
        g.vanishing_line(np.array([[1.0, 0.0, 0.0]]))


@pytest.mark.parametrize("args", [(np.ones(2), np.array([1.0, 2.0])), (np.ones(4), np.arange(4.0))])
@pytest.mark.filterwarnings("ignore:Arrays of 2-dimensional vectors:DeprecationWarning")
def test_vanishing_point_shape_guards(args):
    with pytest.raises(ShapeError):
        g.vanishing_point(*args)


@pytest.mark.parametrize("k", [2.0, -1.0])
def test_vanishing_point_coincident_lines(k):
    l = np.array([0.3, 0.7, 0.1])
    with pytest.raises(DegenerateInputError):
        g.vanishing_point(l, k * l)


@pytest.mark.parametrize("k", [3.0, 7.0, -1.3])
def test_vanishing_point_coincident_lines_up_to_rounding(k):
    l = np.array([0.3, 0.7, 0.1])
    with pytest.raises(DegenerateInputError):
        g.vanishing_point(l, k * l)  # measured: returns e.g. (0.97, -0.24, 0) for k = 3


# -- exactness -----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_vanishing_point_of_imaged_parallels(seed):
    rng = np.random.default_rng(seed)
    H = _plane_homography(rng)
    angle = rng.uniform(0, np.pi)
    q = g.vanishing_point(*_imaged_parallels(H, angle))
    assert q.shape == (3,)
    assert abs(np.linalg.norm(q) - 1) < TOL["unit"]
    assert _dir_err(q, H @ [np.cos(angle), np.sin(angle), 0.0]) < TOL["direction"]


@pytest.mark.parametrize("n_dirs", [2, 3, 6])
@pytest.mark.parametrize("seed", range(6))
def test_vanishing_line_equals_H_inv_T_e3(seed, n_dirs):
    rng = np.random.default_rng(seed)
    H = _plane_homography(rng)
    angles = rng.uniform(0, np.pi, n_dirs)
    q = np.array([g.vanishing_point(*_imaged_parallels(H, a)) for a in angles])
    l = g.vanishing_line(q)
    assert l.shape == (3,)
    assert abs(np.linalg.norm(l) - 1) < TOL["unit"]
    assert _dir_err(l, np.linalg.inv(H).T @ [0, 0, 1.0]) < TOL["direction"]


def test_vanishing_line_ignores_scale_and_sign_of_points():
    rng = np.random.default_rng(4)
    H = _plane_homography(rng)
    q = np.array([g.vanishing_point(*_imaged_parallels(H, a)) for a in (0.1, 1.0, 2.0)])
    scaled = q * np.array([[1e6], [-3.0], [1e-6]])
    assert _dir_err(g.vanishing_line(scaled), g.vanishing_line(q)) < TOL["direction"]


def test_vanishing_line_fronto_parallel_is_line_at_infinity():
    H = K @ np.c_[[1, 0, 0], [0, -1, 0], [0.1, 0.2, 10.0]]  # camera looking straight at the plane
    q = np.array([g.vanishing_point(*_imaged_parallels(H, a)) for a in (0.2, 1.7)])
    assert np.abs(q[:, 2]).max() < 1e-15
    assert _dir_err(g.vanishing_line(q), [0, 0, 1.0]) < TOL["direction"]


@pytest.mark.parametrize("sigma", [0.25, 0.5, 1.0, 2.0])
def test_vanishing_line_accuracy_vs_noise(sigma):
    """Three pairs of imaged parallels fitted to noisy edge points (20 per line): the vanishing line's
    angle and distance errors."""
    rng = np.random.default_rng(9)
    errs = []
    for _ in range(100):
        H = _plane_homography(rng)
        q = []
        for a in np.pi * np.array([0.0, 1 / 3, 2 / 3]) + rng.uniform(0, np.pi):
            lines = []
            d = np.array([np.cos(a), np.sin(a)])
            nrm = np.array([-d[1], d[0]])
            for off in (-2.5, 2.5):
                P = off * nrm + np.linspace(-2, 2, 20)[:, None] * d
                m = np.c_[P, np.ones(20)] @ H.T
                uv = m[:, :2] / m[:, 2:] + rng.normal(0, sigma, (20, 2))
                lines.append(g.fit_line(uv))
            q.append(g.vanishing_point(*lines))
        ln = g.normalise_line(g.vanishing_line(np.array(q)))
        lt = g.normalise_line(np.linalg.inv(H).T @ [0, 0, 1.0])
        if ln[:2] @ lt[:2] < 0:
            ln = -ln
        errs.append([np.degrees(np.arccos(min(1.0, ln[:2] @ lt[:2]))), abs(ln[2] - lt[2]) / abs(lt[2])])
    ang, dist = np.mean(errs, axis=0)
    # (the unit 3-vector direction error is useless here: the far-away line is dominated by c)
    assert ang < TOL["line_angle_deg_per_sigma"] * sigma  # measured 0.40 deg sigma
    assert dist < TOL["line_dist_rel_per_sigma"] * sigma  # measured 0.0079 sigma
