"""labtool.geometry.homography: normalised DLT and point mapping."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labtool import geometry as g
from labtool.errors import DegenerateInputError, ShapeError

TOL = {
    "H_exact_rel": 1e-10,  # max |H - H_true| / |H_true| (both with H[2, 2] = 1), noise-free
    "map_exact_px": 1e-9,  # apply_homography of the fitted H vs the exact images
    "round_trip_px": 1e-9,  # H then H^-1 back to the source (target units ~ 1)
    "reproj_per_sigma": 1.0,  # mean reprojection error of noise-free points per px noise (12 points)
}

SETTINGS = settings(deadline=None, max_examples=40, derandomize=True, database=None)

K = np.array([[1000, 2, 200], [0, 900, 100], [0, 0, 1.0]])


def _plane_homography(rng) -> np.ndarray:
    """``H_image_target`` of a random spec 0.7 pose (tilt 20-60 deg, distance 8-12)."""
    th, ph = np.radians(rng.uniform(20, 60)), rng.uniform(0, 2 * np.pi)
    C = rng.uniform(8, 12) * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    R, t = g.look_at(C, np.r_[rng.uniform(-1, 1, 2), 0.0], rng.uniform(0, 2 * np.pi))
    H = K @ np.c_[R[:, 0], R[:, 1], t]
    return H / H[2, 2]


def _target(rng, n):
    return rng.uniform(-3, 3, (n, 2))


def _project(H, P):
    m = np.c_[P, np.ones(len(P))] @ H.T
    return m[:, :2] / m[:, 2:]


# -- shapes ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("src", "dst"),
    [(np.zeros((6, 3)), np.zeros((6, 2))), (np.zeros((6, 2)), np.zeros((5, 2))), (np.zeros(12), np.zeros(12)),
     (np.zeros((6, 2)), np.zeros((6, 3)))],
)
def test_homography_dlt_shape_guard(src, dst):
    with pytest.raises(ShapeError):
        g.homography_dlt(src, dst)


def test_apply_homography_shape_guard():
    with pytest.raises(ShapeError):
        g.apply_homography(np.eye(3), np.zeros((4, 3)))


@pytest.mark.parametrize("H", [np.eye(2), np.eye(3, 4)])
def test_apply_homography_H_shape_guards(H):
    with pytest.raises(ShapeError):
        g.apply_homography(H, np.ones((4, 2)))


def test_homography_dlt_too_few_points():
    rng = np.random.default_rng(0)
    P = _target(rng, 3)
    with pytest.raises(DegenerateInputError):
        g.homography_dlt(P, P + 1)


def test_output_shapes():
    rng = np.random.default_rng(0)
    H0 = _plane_homography(rng)
    P = _target(rng, 7)
    H = g.homography_dlt(P, _project(H0, P))
    assert H.shape == (3, 3)
    assert H[2, 2] == pytest.approx(1.0, abs=1e-15)
    assert g.apply_homography(H, P).shape == (7, 2)


# -- exactness and round trip ----------------------------------------------------------------


@pytest.mark.parametrize("n", [4, 5, 12, 100])
@pytest.mark.parametrize("seed", range(4))
def test_homography_dlt_exact(n, seed):
    rng = np.random.default_rng(seed)
    H0 = _plane_homography(rng)
    P = _target(rng, n)
    Q = _project(H0, P)
    H = g.homography_dlt(P, Q)
    assert np.abs(H - H0).max() / np.abs(H0).max() < TOL["H_exact_rel"]
    assert np.abs(g.apply_homography(H, P) - Q).max() < TOL["map_exact_px"]
    # H_src_dst from the swapped correspondences is the inverse
    Hi = g.homography_dlt(Q, P)
    Hinv = np.linalg.inv(H0)
    assert np.abs(Hi - Hinv / Hinv[2, 2]).max() / np.abs(Hinv).max() < TOL["H_exact_rel"]


@pytest.mark.parametrize("seed", range(4))
def test_apply_homography_round_trip(seed):
    rng = np.random.default_rng(seed)
    H = _plane_homography(rng)
    P = _target(rng, 50)
    back = g.apply_homography(np.linalg.inv(H), g.apply_homography(H, P))
    assert np.abs(back - P).max() < TOL["round_trip_px"]


def test_homography_dlt_collinear_raises():
    P = np.c_[np.linspace(0, 4, 6), np.zeros(6)]
    with pytest.raises(DegenerateInputError):
        g.homography_dlt(P, P * 2 + 1)


def test_homography_dlt_four_points_three_collinear_raises():
    src = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    with pytest.raises(DegenerateInputError):
        g.homography_dlt(src, 3 * src + [5.0, 7.0])  # measured: returns H with H[1, 1] = -15.9


@pytest.mark.parametrize("sigma", [0.25, 0.5, 1.0, 2.0])
def test_homography_dlt_accuracy_vs_noise(sigma):
    """Mean reprojection error of the true (noise-free) image points with H fitted to noisy ones."""
    rng = np.random.default_rng(11)
    err = []
    for _ in range(100):
        H0 = _plane_homography(rng)
        P = _target(rng, 12)
        Q = _project(H0, P)
        H = g.homography_dlt(P, Q + rng.normal(0, sigma, Q.shape))
        err.append(np.linalg.norm(g.apply_homography(H, P) - Q, axis=1).mean())
    assert np.mean(err) < TOL["reproj_per_sigma"] * sigma  # measured 0.70 sigma


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(1e-3, 1e3))
def test_homography_dlt_scale_of_source_irrelevant(seed, scale):
    """Scaling the target (unknown printed size) only rescales the first two columns of H."""
    rng = np.random.default_rng(seed)
    H0 = _plane_homography(rng)
    P = _target(rng, 12)
    Q = _project(H0, P)
    H = g.homography_dlt(scale * P, Q)
    assert np.abs(H @ np.diag([scale, scale, 1.0]) - H0).max() / np.abs(H0).max() < TOL["H_exact_rel"]
