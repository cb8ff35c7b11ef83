"""labtool.geometry.conic_pencil: conic-conic intersection (pencil of conics and the book's
quartic, spec 3.3) and the concentric-circle eigenproblem (spec 4.2-4.3, 4.7). Exact synthetic
data from random planar poses; tolerances in TOL."""

from __future__ import annotations

import numpy as np
import pytest

from labtool import geometry as g
from labtool.errors import DegenerateInputError, ShapeError

TOL = {
    "parallel": 1e-10,  # |m x m_true| for unit complex points, noise-free
    "crossing_px": 1e-8,  # real intersections against the projected crossings
    "solvers_agree_px": 1e-6,  # pencil vs quartic intersections, noise-free (quartic conditioning)
    "eig_rel": 1e-10,  # generalised eigenvalues of a concentric pair
    "centre_px": 1e-9,  # imaged centre
    "line_parallel": 1e-12,  # vanishing line vs H^-T (0, 0, 1)
    "rank1": 1e-10,  # s2/s1 of sigma0 E2 - E1
}

K = np.array([[1000.0, 2.0, 200.0], [0.0, 900.0, 100.0], [0.0, 0.0, 1.0]])


def _pose(rng: np.random.Generator) -> np.ndarray:
    """Homography ``K [r1 r2 t]`` of a random pose of spec 0.7 (tilt 20-60 degrees)."""
    th, ph, d = np.deg2rad(rng.uniform(20, 60)), rng.uniform(0, 2 * np.pi), rng.uniform(8, 12)
    C = d * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    z = np.array([*rng.uniform(-1, 1, 2), 0.0]) - C
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    R = g.rotation_about(np.array([0.0, 0.0, 1.0]), rng.uniform(0, 2 * np.pi)) @ np.array(
        [x, np.cross(z, x), z]
    )
    return K @ np.column_stack([R[:, 0], R[:, 1], -R @ C])


def _circle(c, r) -> np.ndarray:
    return np.array([[1, 0, -c[0]], [0, 1, -c[1]], [-c[0], -c[1], c[0] ** 2 + c[1] ** 2 - r * r]], float)


def _cross_norm(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return float(np.linalg.norm(np.cross(a, b)))


@pytest.mark.parametrize("seed", range(5))
def test_intersecting_circles_pencil(seed):
    rng = np.random.default_rng(seed)
    H = _pose(rng)
    E1 = g.transform_conic(_circle((-1.5, 0), 2.5), H)
    E2 = g.transform_conic(_circle((1.5, 0), 2.5), H)
    X = g.intersect_conics(E1, E2)
    assert X.real.sum() == 2  # two real and two complex roots
    mJ = H @ np.array([1, 1j, 0])
    cp = X.points[~X.real]
    errs = sorted(min(_cross_norm(p, mJ), _cross_norm(p, mJ.conj())) for p in cp)
    assert errs[-1] < TOL["parallel"]
    # the conjugate pair: one is parallel to h1 + j h2, the other to h1 - j h2
    assert _cross_norm(cp[0], cp[1].conj()) < TOL["parallel"]
    real = X.points[X.real].real
    found = real[:, :2] / real[:, 2:]
    truth = g.apply_homography(H, np.array([[0.0, 2.0], [0.0, -2.0]]))
    d = np.linalg.norm(found[:, None] - truth[None], axis=2).min(axis=1)
    assert d.max() < TOL["crossing_px"]
    # the other line of the degenerate member is the vanishing line
    lv = np.linalg.inv(H).T @ [0, 0, 1]
    assert min(_cross_norm(X.lines[0], lv), _cross_norm(X.lines[1], lv)) < 1e-9


@pytest.mark.parametrize("seed", range(5))
def test_quartic_reference_agrees_with_pencil(seed):
    rng = np.random.default_rng(100 + seed)
    H = _pose(rng)
    E1 = g.transform_conic(_circle((-1.5, 0.3), 2.5), H)
    E2 = g.transform_conic(_circle((1.5, 0), 2.0), H)
    uv = g.intersect_conics_quartic(E1, E2)
    X = g.intersect_conics(E1, E2)
    pen = X.points[:, :2] / X.points[:, 2:]
    for p in uv:  # each quartic root matches a pencil root
        assert np.min(np.abs(pen - p).max(axis=1)) < TOL["solvers_agree_px"] * (1 + np.abs(p).max())
    m = np.c_[uv, np.ones(4)]
    for E in (E1, E2):  # and lies on both conics
        assert np.abs(np.einsum("ni,ij,nj->n", m, E, m)).max() < 1e-8


def test_depressed_quartic_substitution_sign():
    # y^4 + p y^2 + q y + r from a v-quartic with known roots: the corrected v = y - b/(4a)
    roots = np.array([1.0, -2.0, 0.5 + 1j, 0.5 - 1j])
    a, b, c, d, e = np.real(np.poly(roots))
    p = (8 * a * c - 3 * b**2) / (8 * a**2)
    q = (b**3 - 4 * a * b * c + 8 * a**2 * d) / (8 * a**3)
    r = (-3 * b**4 + 256 * a**3 * e - 64 * a**2 * b * d + 16 * a * b**2 * c) / (256 * a**4)
    v = np.roots([1, 0, p, q, r]) - b / (4 * a)
    assert np.allclose(np.sort_complex(v), np.sort_complex(roots))


def test_concentric_circles_have_no_real_intersection():
    H = _pose(np.random.default_rng(7))
    X = g.intersect_conics(g.transform_conic(_circle((0, 0), 1), H), g.transform_conic(_circle((0, 0), 3), H))
    assert not X.real.any()
    X = g.intersect_conics(
        g.transform_conic(_circle((-3, 0), 1), H), g.transform_conic(_circle((3, 0), 1), H)
    )
    assert not X.real.any()  # separate circles: two complex pairs as well


def test_split_degenerate_conic_recovers_lines():
    rng = np.random.default_rng(3)
    for _ in range(10):
        l1, l2 = rng.normal(size=3), rng.normal(size=3)
        D = np.outer(l1, l2) + np.outer(l2, l1)
        a, b = g.split_degenerate_conic(D)
        pairs = sorted([_cross_norm(a, l1) + _cross_norm(b, l2), _cross_norm(a, l2) + _cross_norm(b, l1)])
        assert pairs[0] < 1e-10
    l = rng.normal(size=3)
    a, b = g.split_degenerate_conic(np.outer(l, l))
    assert _cross_norm(a, l) < 1e-12 and _cross_norm(b, l) < 1e-12


@pytest.mark.parametrize("seed", range(5))
def test_concentric_centre_exact(seed):
    rng = np.random.default_rng(seed)
    H = _pose(rng)
    r1, r2 = 1.0, 3.0
    E1, E2 = g.transform_conic(_circle((0, 0), r1), H), g.transform_conic(_circle((0, 0), r2), H)
    sol = g.concentric_centre(E1, E2)
    w = np.sort(sol.eigenvalues.real)
    s0 = np.median(w)
    expect = np.sort([s0, s0, s0 * r1**2 / r2**2])
    assert np.abs(w - expect).max() < TOL["eig_rel"] * abs(s0)
    assert np.abs(sol.eigenvalues.imag).max() < TOL["eig_rel"] * abs(s0)
    c_true = g.apply_homography(H, np.zeros((1, 2)))[0]
    assert np.linalg.norm(sol.centre - c_true) < TOL["centre_px"]
    assert _cross_norm(sol.vanishing_line, np.linalg.inv(H).T @ [0, 0, 1]) < TOL["line_parallel"]
    assert sol.split < 1e-8
    # at the double eigenvalue sigma0 E2 - E1 (unit-norm E1, E2 of the eigenproblem) has rank 1
    T = g.conic_normaliser(E1, E2)
    Ti = np.linalg.inv(T)
    A, B = Ti.T @ E1 @ Ti, Ti.T @ E2 @ Ti
    A, B = A / np.linalg.norm(A), B / np.linalg.norm(B)
    double = next(x for k, x in enumerate(sol.eigenvalues) if k != sol.distinct).real
    s = np.linalg.svd(double * B - A, compute_uv=False)
    assert s[1] / s[0] < TOL["rank1"]


def test_concentric_equal_radii_is_degenerate():
    H = _pose(np.random.default_rng(1))
    E = g.transform_conic(_circle((0, 0), 2), H)
    with pytest.raises(DegenerateInputError, match="equal radii") as err:
        g.concentric_centre(E, E)
    assert "ratio" in err.value.advice
    with pytest.raises(DegenerateInputError, match="same"):
        g.intersect_conics(E, E)


def test_concentric_needs_ellipses():
    hyperbola = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    with pytest.raises(DegenerateInputError, match="ellipses"):
        g.concentric_centre(hyperbola, np.diag([1.0, 1.0, -4.0]))


def test_shape_guards():
    with pytest.raises(ShapeError):
        g.intersect_conics(np.eye(2), np.eye(3))
    with pytest.raises(ShapeError):
        g.concentric_centre(np.eye(3), np.zeros(3))
