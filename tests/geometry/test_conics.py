"""labtool.geometry.conics: conic fitting (book eq. 3.5, spec 0.1), ellipse parameters and the
line-conic intersection (spec 0.2). Exact synthetic data only; tolerances in TOL."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labtool import geometry as g
from labtool.errors import DegenerateInputError, ShapeError

TOL = {
    "conic_exact": 1e-10,  # max |E - E_true| of unit-Frobenius conics, noise-free
    "sampson_norm_px": 1e-9,  # geometric residual of exact points, Hartley-normalised fit
    "sampson_raw_px": 1e-5,  # the same for the book's raw fit (ill-conditioned, still "exact")
    "conditioning_gain": 100.0,  # raw residual / normalised residual on a small far-off ellipse
    "cond_norm_max": 100.0,  # condition number s1/s5 of the Hartley-normalised design matrix
    "cond_raw_min": 1e4,  # ... and of the raw pixel design matrix
    "param_exact": 1e-9,  # ellipse centre / axes (px) and angle (rad) round trips
    "on_curve": 1e-12,  # |l.m| and |m^T E m| for unit m and unit E
    "parallel": 1e-12,  # |m x m_true| for unit complex points
    "sampson_first_order": 1e-8,  # Sampson vs true distance at 1e-3 px off a r = 100 px circle
    "centre_per_sigma": 1.2,  # mean centre error / sigma (12 points, a = 300, b = 150 px)
    "axis_per_sigma": 1.1,  # mean semi-axis error / sigma
}

SETTINGS = settings(deadline=None, max_examples=40, derandomize=True, database=None)


def _ellipse(centre=(600.0, 400.0), a=300.0, b=150.0, angle=0.4) -> np.ndarray:
    return g.conic_from_ellipse(np.array(centre, float), a, b, angle)


def _same_conic(E1: np.ndarray, E2: np.ndarray) -> float:
    """Max abs difference of two conics after unit-Frobenius normalisation (sign-free)."""
    E1 = E1 / np.linalg.norm(E1)
    E2 = E2 / np.linalg.norm(E2)
    return float(min(np.abs(E1 - E2).max(), np.abs(E1 + E2).max()))


def _design(points: np.ndarray) -> np.ndarray:
    u, v = points[:, 0], points[:, 1]
    return np.column_stack([u * u, v * v, np.ones_like(u), 2 * u * v, 2 * u, 2 * v])


# -- shapes and errors ------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.zeros((12, 3)), np.zeros(12), np.zeros((2, 6, 2))])
def test_fit_conic_shape_guard(bad):
    with pytest.raises(ShapeError):
        g.fit_conic(bad)
    with pytest.raises(ShapeError):
        g.fit_ellipse(bad)


def test_fit_conic_too_few_points():
    P = g.sample_ellipse(_ellipse(), np.linspace(0, 2 * np.pi, 4, endpoint=False))
    with pytest.raises(DegenerateInputError):
        g.fit_conic(P)


def test_fit_conic_output_shape_and_norm():
    P = g.sample_ellipse(_ellipse(), np.linspace(0, 2 * np.pi, 12, endpoint=False))
    E = g.fit_conic(P)
    assert E.shape == (3, 3)
    assert np.allclose(E, E.T, atol=0)
    assert abs(np.linalg.norm(E) - 1) < 1e-14
    # interior negative (module docstring)
    c = np.r_[g.ellipse_centre(E), 1.0]
    assert c @ E @ c < 0


@pytest.mark.parametrize(
    ("func", "args"),
    [
        ("intersect_line_conic", (np.ones(4), np.eye(3))),
        ("intersect_line_conic", (np.ones(3), np.eye(2))),
        ("sampson_distance", (np.eye(3), np.ones((4, 3)))),
        ("transform_conic", (np.eye(3), np.eye(2))),
        ("ellipse_centre", (np.eye(2),)),
    ],
)
def test_shape_guards(func, args):
    with pytest.raises(ShapeError):
        getattr(g, func)(*args)


# -- exactness on noise-free data ---------------------------------------------------------------


@pytest.mark.parametrize("normalise", [True, False])
@pytest.mark.parametrize("n", [6, 12, 50])
def test_fit_conic_exact(n, normalise):
    rng = np.random.default_rng(10 + n)
    E0 = _ellipse()
    P = g.sample_ellipse(E0, rng.uniform(0, 2 * np.pi, n))
    E = g.fit_conic(P, normalise=normalise)
    assert _same_conic(E, E0) < TOL["conic_exact"]
    tol = TOL["sampson_norm_px"] if normalise else TOL["sampson_raw_px"]
    assert np.abs(g.sampson_distance(E, P)).max() < tol


@pytest.mark.parametrize("normalise", [True, False])
def test_fit_conic_exact_five_points(normalise):
    E0 = _ellipse()
    P = g.sample_ellipse(E0, np.array([0.1, 1.3, 2.2, 3.9, 5.0]))
    E = g.fit_conic(P, normalise=normalise)
    # exactly determined: the null vector is the 6th right singular vector of the 5x6 system.
    # The raw (book) fit is ill-conditioned at pixel scale: measured 1.7e-9 px against 4e-14.
    tol = TOL["sampson_norm_px"] if normalise else 1e3 * TOL["sampson_norm_px"]
    assert np.abs(g.sampson_distance(E, P)).max() < tol
    assert _same_conic(E, E0) < (TOL["conic_exact"] if normalise else 1e3 * TOL["conic_exact"])


def test_fit_conic_normalised_better_conditioned():
    """Both fits are exact noise-free, but the raw pixel system is far worse conditioned: its
    round-off residual is orders of magnitude larger, and so is its condition number with pixel
    noise (small ellipse far from the origin, the worst case for the raw book version)."""
    rng = np.random.default_rng(3)
    E0 = _ellipse(centre=(1000.0, 800.0), a=60.0, b=40.0, angle=0.3)
    P = g.sample_ellipse(E0, rng.uniform(0, 2 * np.pi, 12))
    res_n = np.abs(g.sampson_distance(g.fit_conic(P), P)).max()
    res_r = np.abs(g.sampson_distance(g.fit_conic(P, normalise=False), P)).max()
    assert res_n < TOL["sampson_norm_px"]
    assert res_r < TOL["sampson_raw_px"]
    assert res_r > TOL["conditioning_gain"] * res_n  # measured: 2e-7 px vs 1.5e-12 px

    noisy = P + rng.normal(0, 1.0, P.shape)
    T = g.hartley_normalisation(noisy)
    pn = noisy @ T[:2, :2].T + T[:2, 2]
    s_n = np.linalg.svd(_design(pn), compute_uv=False)
    s_r = np.linalg.svd(_design(noisy), compute_uv=False)
    assert s_n[0] / s_n[-2] < TOL["cond_norm_max"]  # measured ~5
    assert s_r[0] / s_r[-2] > TOL["cond_raw_min"]  # measured ~1e6 here


@pytest.mark.parametrize("sigma", [0.25, 0.5, 1.0, 2.0])
def test_fit_conic_accuracy_vs_noise(sigma):
    """Centre and semi-axes of the fitted ellipse vs truth, 12 points, pixel-scale noise."""
    rng = np.random.default_rng(100)
    E0 = _ellipse()
    errs = {True: [], False: []}
    for _ in range(200):
        P = g.sample_ellipse(E0, np.sort(rng.uniform(0, 2 * np.pi, 12))) + rng.normal(0, sigma, (12, 2))
        for norm in (True, False):
            c, a, b, _ = g.ellipse_parameters(g.fit_ellipse(P) if norm else g.fit_conic(P, normalise=False))
            errs[norm].append([np.linalg.norm(c - [600, 400]), abs(a - 300), abs(b - 150)])
    for norm in (True, False):
        m = np.mean(errs[norm], axis=0)
        assert m[0] < TOL["centre_per_sigma"] * sigma, (norm, m)  # measured 0.81 sigma (both fits)
        assert max(m[1], m[2]) < TOL["axis_per_sigma"] * sigma, (norm, m)  # measured 0.72 sigma (major)


@SETTINGS
@given(
    angle=st.floats(-np.pi, np.pi),
    scale=st.floats(0.01, 100.0),
    tx=st.floats(-1000, 1000),
    ty=st.floats(-1000, 1000),
)
def test_fit_conic_similarity_covariant(angle, scale, tx, ty):
    """Fitting transformed points equals transforming the fit: ``fit(S P) = S^-T fit(P) S^-1``."""
    rng = np.random.default_rng(0)
    E0 = _ellipse()
    P = g.sample_ellipse(E0, rng.uniform(0, 2 * np.pi, 12))
    c, s = np.cos(angle), np.sin(angle)
    S = np.array([[scale * c, -scale * s, tx], [scale * s, scale * c, ty], [0, 0, 1.0]])
    E1 = g.fit_conic(g.apply_homography(S, P))
    assert _same_conic(E1, g.transform_conic(g.fit_conic(P), S)) < TOL["conic_exact"]


# -- ellipse helpers ---------------------------------------------------------------------------


def test_fit_ellipse_rejects_hyperbola():
    u = np.linspace(1, 6, 12)
    P = np.c_[u, 2.0 / u]  # u v = 2
    assert not g.is_ellipse(g.fit_conic(P))
    with pytest.raises(DegenerateInputError):
        g.fit_ellipse(P)


@pytest.mark.parametrize(
    ("E", "expected"),
    [
        (g.conic_from_coefficients(1, 1, -1, 0, 0, 0), True),  # unit circle
        (g.conic_from_coefficients(1, 1, 1, 0, 0, 0), False),  # imaginary ellipse x^2 + y^2 + 1 = 0
        (g.conic_from_coefficients(1, -1, -1, 0, 0, 0), False),  # hyperbola
        (g.conic_from_coefficients(0, 0, 0, 1, 0, 0), False),  # degenerate pair of lines u v = 0
        (-g.conic_from_coefficients(1, 4, -1, 0, 0, 0), True),  # sign does not matter
    ],
)
def test_is_ellipse(E, expected):
    assert bool(g.is_ellipse(E)) is expected


def test_normalise_conic():
    E0 = _ellipse()
    for k in (-3.0, 1e-6, 1e6):
        E = g.normalise_conic(k * E0)
        assert abs(np.linalg.norm(E) - 1) < 1e-14
        assert np.abs(E - E0).max() < 1e-15  # same sign: interior negative
    Easym = E0.copy()
    Easym[0, 1] += 0.1
    Easym[1, 0] -= 0.1
    assert np.allclose(g.normalise_conic(Easym), E0, atol=1e-15)  # symmetrised


def test_conic_from_coefficients_layout():
    E = g.conic_from_coefficients(1, 2, 3, 4, 5, 6)
    u, v = 0.7, -1.3
    m = np.array([u, v, 1.0])
    assert m @ E @ m == pytest.approx(u * u + 2 * v * v + 3 + 8 * u * v + 10 * u + 12 * v, abs=1e-12)


@pytest.mark.parametrize(("centre", "a", "b", "angle"), [((0, 0), 2, 1, 0.0), ((600, 400), 300, 150, 0.4),
                                                         ((-5, 12), 7, 6.9, -1.2), ((10, 10), 5, 5, 0.0)])
def test_ellipse_parameters_round_trip(centre, a, b, angle):
    E = g.conic_from_ellipse(np.array(centre, float), a, b, angle)
    c, a1, b1, ang1 = g.ellipse_parameters(E)
    tol = TOL["param_exact"] * max(a, 1)
    assert np.abs(c - centre).max() < tol
    assert g.ellipse_centre(E) == pytest.approx(np.array(centre, float), abs=tol)
    assert abs(a1 - a) < tol
    assert abs(b1 - b) < tol
    assert a1 >= b1
    if a != b:  # angle undefined for a circle
        d = (ang1 - angle + np.pi / 2) % np.pi - np.pi / 2
        assert abs(d) < TOL["param_exact"]


def test_sample_ellipse_points_on_conic():
    E = _ellipse()
    t = np.linspace(0, 2 * np.pi, 17)
    P = g.sample_ellipse(E, t)
    assert P.shape == (17, 2)
    assert np.abs(g.sampson_distance(E, P)).max() < 1e-9
    # parametric angle 0 is the end of the major axis: distance a from the centre
    assert np.linalg.norm(P[0] - [600, 400]) == pytest.approx(300, abs=1e-9)
    minor_end = g.sample_ellipse(E, np.array([np.pi / 2]))[0]
    assert np.linalg.norm(minor_end - [600, 400]) == pytest.approx(150, abs=1e-9)


def test_transform_conic_round_trip():
    rng = np.random.default_rng(5)
    E = _ellipse()
    H = np.array([[1.1, 0.2, 30], [-0.1, 0.9, -20], [1e-4, -2e-4, 1.0]])
    P = g.sample_ellipse(E, rng.uniform(0, 2 * np.pi, 20))
    E1 = g.transform_conic(E, H)
    assert np.abs(g.sampson_distance(E1, g.apply_homography(H, P))).max() < 1e-8
    assert _same_conic(g.transform_conic(E1, np.linalg.inv(H)), E) < TOL["conic_exact"]


def test_sampson_distance_circle():
    E = g.conic_from_ellipse(np.zeros(2), 100.0, 100.0, 0.0)
    ang = np.linspace(0, 2 * np.pi, 9)
    for delta in (1e-3, -1e-3):
        P = (100.0 + delta) * np.c_[np.cos(ang), np.sin(ang)]
        d = g.sampson_distance(E, P)
        assert d.shape == (9,)
        assert np.abs(d - delta).max() < TOL["sampson_first_order"]  # signed: outside positive


# -- line-conic intersection (spec 0.2) ---------------------------------------------------------


def _imaged_circle_and_vanishing_line(seed: int):
    rng = np.random.default_rng(seed)
    K = np.array([[1000, 2, 200], [0, 900, 100], [0, 0, 1.0]])
    th, ph = np.radians(rng.uniform(20, 60)), rng.uniform(0, 2 * np.pi)
    C = rng.uniform(8, 12) * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    R, t = g.look_at(C, np.r_[rng.uniform(-1, 1, 2), 0.0], rng.uniform(0, 2 * np.pi))
    H = K @ np.c_[R[:, 0], R[:, 1], t]
    circle = g.conic_from_ellipse(rng.uniform(-1, 1, 2), 3.0, 3.0, 0.0)
    E = g.transform_conic(circle, H)
    l = np.linalg.inv(H).T @ [0, 0, 1.0]
    return H, E, l


@pytest.mark.parametrize("seed", range(5))
def test_intersect_vanishing_line_imaged_circle(seed):
    H, E, l = _imaged_circle_and_vanishing_line(seed)
    m1, m2, disc = g.intersect_line_conic(l / np.linalg.norm(l), E)
    assert m1.shape == m2.shape == (3,)
    assert disc < 0
    for m in (m1, m2):
        assert abs(np.linalg.norm(m) - 1) < 1e-14
        assert abs(l @ m) / np.linalg.norm(l) < TOL["on_curve"]
        assert abs(m @ E @ m) < TOL["on_curve"]
    # complex conjugate pair, up to the arbitrary phase
    assert np.linalg.norm(np.cross(m2, m1.conj())) < TOL["parallel"]
    # and they are the imaged circular points H (1, +-j, 0)
    mJ = g.unit(H @ np.array([1, 1j, 0]))
    errs = sorted(np.linalg.norm(np.cross(m, mJ)) for m in (m1, m2))
    assert errs[0] < TOL["parallel"]
    assert errs[1] > 0.1


def test_intersect_line_conic_real_points():
    E = g.conic_from_ellipse(np.array([0.0, 0.0]), 2.0, 1.0, 0.0)
    l = np.array([1.0, 0.0, -1.0])  # u = 1: meets at (1, +-sqrt(3)/2)
    m1, m2, disc = g.intersect_line_conic(l, E)
    assert disc > 0
    pts = sorted(np.real(m[:2] / m[2])[1] for m in (m1, m2))
    assert np.abs(np.imag(m1)).max() < 1e-15
    assert pts == pytest.approx([-np.sqrt(3) / 2, np.sqrt(3) / 2], abs=1e-12)


def test_intersect_line_conic_tangent():
    E = g.conic_from_ellipse(np.array([0.0, 0.0]), 2.0, 1.0, 0.0)
    m0 = np.array([2 * np.cos(0.7), np.sin(0.7), 1.0])
    m1, m2, disc = g.intersect_line_conic(E @ m0, E)  # the tangent at m0 (the polar line)
    assert abs(disc) < 1e-12
    for m in (m1, m2):
        assert np.real(m[:2] / m[2]) == pytest.approx(m0[:2], abs=1e-6)


@pytest.mark.parametrize(
    ("E", "l", "expected_v"),
    [
        # circle u^2 + (v - 1)^2 = 1 and the line u = 0: the SVD basis of l = (1, 0, 0) is e2, e3 and
        # e3 = (0, 0, 1), the origin, is on the circle. Expected: the real points (0, 0) and (0, 2).
        (g.conic_from_coefficients(1, 1, 0, 0, 0, -1), np.array([1.0, 0.0, 0.0]), [0.0, 2.0]),
        # the ellipse u^2/4 + v^2 = 1 and its tangent u = 2: the basis contains the tangent point (2, 0)
        (g.conic_from_ellipse(np.zeros(2), 2.0, 1.0, 0.0), np.array([1.0, 0.0, -2.0]), [0.0, 0.0]),
    ],
)
def test_intersect_line_conic_basis_point_on_conic(E, l, expected_v):
    m1, m2, disc = g.intersect_line_conic(l, E)
    assert disc >= -1e-12
    vs = sorted(np.real(m[1] / m[2]) for m in (m1, m2))
    assert vs == pytest.approx(expected_v, abs=1e-6)
