"""labtool.geometry.iac: the image of the absolute conic (spec 0.3-0.6 and section 1 tests)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labtool import geometry as g
from labtool.errors import DegenerateInputError, ShapeError
from labtool.sim.protocols import spec_protocol_pose

TOL = {
    "identity": 1e-12,  # |m_J^T Theta m_J| for unit m_J and unit-Frobenius Theta (spec 1)
    "cholesky_rel": 1e-10,  # K_from_iac(iac_from_K(K)) vs K, relative to |K| (spec 1)
    "closed_vs_cholesky_rel": 1e-10,  # the two extractions agree (spec 1)
    "solve_rel": 1e-9,  # K from solve_iac of exact rows, relative per entry (|entry| >= 1)
    "v_row": 1e-12,  # a^T Theta b vs v(a, b) . theta (relative)
    "unit": 1e-14,
}

SETTINGS = settings(deadline=None, max_examples=60, derandomize=True, database=None)

K_BOOK = np.array([[1000, 2, 200], [0, 900, 100], [0, 0, 1.0]])


def protocol_pose(rng) -> tuple[np.ndarray, np.ndarray]:
    """Spec 0.7: tilt 20-60 deg, azimuth, distance 8-12, look-at target in [-1, 1]^2, roll."""
    return spec_protocol_pose(rng)


def imaged_circular_point(K, R, t) -> np.ndarray:
    """``m_J = H (1, j, 0) = h1 + j h2`` for ``H = K [r1 r2 t]``, unit complex norm."""
    H = K @ np.c_[R[:, 0], R[:, 1], t]
    return g.unit(H[:, 0] + 1j * H[:, 1])


def rows_for(K, poses) -> np.ndarray:
    return np.vstack([g.circular_point_rows(imaged_circular_point(K, R, t)) for R, t in poses])


def _rel_err(K1, K0) -> float:
    return float(np.abs(K1 - K0).max() / np.abs(K0).max())


def _entry_err(K1, K0) -> float:
    return float(np.max(np.abs(K1 - K0) / np.maximum(np.abs(K0), 1.0)))


def _Rz(a):
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


# -- shapes -------------------------------------------------------------------------------


def test_output_shapes():
    rng = np.random.default_rng(0)
    mJ = imaged_circular_point(K_BOOK, *protocol_pose(rng))
    rows = g.circular_point_rows(mJ)
    assert rows.shape == (2, 6)
    assert np.abs(np.linalg.norm(rows, axis=1) - 1).max() < TOL["unit"]
    assert g.v_row(np.ones(3), np.ones(3)).shape == (6,)
    assert g.theta_to_matrix(np.arange(6.0)).shape == (3, 3)
    Th = g.iac_from_K(K_BOOK)
    assert Th.shape == (3, 3)
    assert g.K_from_iac(Th).shape == (3, 3)
    assert g.K_from_iac_closed_form(Th).shape == (3, 3)
    sol = g.solve_iac(rows_for(K_BOOK, [protocol_pose(rng) for _ in range(3)]))
    assert sol.Theta.shape == (3, 3)
    assert sol.singular_values.shape == (6,)
    assert np.all(np.diff(sol.singular_values) <= 0)


@pytest.mark.parametrize(
    ("func", "args"),
    [
        ("v_row", (np.ones(4), np.ones(4))),  # silently uses the first 3 entries
        ("circular_point_rows", (np.ones(4) + 1j * np.arange(4.0),)),  # silently returns (2, 6)
        ("theta_to_matrix", (np.ones(5),)),
        ("iac_from_K", (np.eye(2),)),  # silently returns (2, 2)
        ("K_from_iac", (np.eye(4),)),  # silently returns (4, 4)
        ("K_from_iac_closed_form", (np.eye(4),)),  # silently reads the top-left 3x3
        ("solve_iac", (np.ones((8, 5)),)),
        ("solve_iac", (np.ones(6),)),
    ],
)
def test_shape_guards(func, args):
    with pytest.raises(ShapeError):
        getattr(g, func)(*args)


# -- building blocks ---------------------------------------------------------------------------


def test_v_row_bilinear_identity():
    rng = np.random.default_rng(1)
    Th = g.iac_from_K(K_BOOK)
    theta = np.array([Th[0, 0], Th[0, 1], Th[1, 1], Th[0, 2], Th[1, 2], Th[2, 2]])
    for _ in range(10):
        a, b = rng.normal(size=3), rng.normal(size=3)
        assert abs(a @ Th @ b - g.v_row(a, b) @ theta) < TOL["v_row"] * np.linalg.norm(a) * np.linalg.norm(b)
        ac = a + 1j * rng.normal(size=3)
        assert abs(ac @ Th @ ac - g.v_row(ac, ac) @ theta) < TOL["v_row"] * np.linalg.norm(ac) ** 2


def test_theta_to_matrix_layout():
    M = g.theta_to_matrix(np.array([1.0, 2, 3, 4, 5, 6]))
    assert np.array_equal(M, [[1, 2, 4], [2, 3, 5], [4, 5, 6]])


def test_iac_from_K():
    Th = g.iac_from_K(K_BOOK)
    Ki = np.linalg.inv(K_BOOK)
    ref = Ki.T @ Ki
    assert abs(np.linalg.norm(Th) - 1) < TOL["unit"]
    assert np.abs(Th - ref / np.linalg.norm(ref)).max() < 1e-15
    assert np.all(np.linalg.eigvalsh(Th) > 0)


def test_circular_point_rows_phase_and_scale_invariant():
    """The phase of m_J only mixes the two rows (spec 0.3): the row space is unchanged."""
    rng = np.random.default_rng(2)
    mJ = imaged_circular_point(K_BOOK, *protocol_pose(rng))
    A = g.circular_point_rows(mJ)
    for z in (np.exp(0.7j), -3.0, 1e-5j):
        B = g.circular_point_rows(z * mJ)
        # each row of B is in the span of A's rows
        resid = B - (B @ np.linalg.pinv(A)) @ A
        assert np.abs(resid).max() < 1e-12


def test_circular_point_rows_are_zhangs_constraints():
    """Spec 1: the rows reduce to h1^T Theta h2 = 0 and h1^T Theta h1 = h2^T Theta h2."""
    rng = np.random.default_rng(3)
    R, t = protocol_pose(rng)
    H = K_BOOK @ np.c_[R[:, 0], R[:, 1], t]
    h1, h2 = H[:, 0], H[:, 1]
    Z = np.vstack([g.v_row(h1, h1) - g.v_row(h2, h2), g.v_row(h1, h2)])
    Z /= np.linalg.norm(Z, axis=1, keepdims=True)
    A = g.circular_point_rows(h1 + 1j * h2)
    assert np.abs(Z - (Z @ np.linalg.pinv(A)) @ A).max() < 1e-12


# -- spec section 1 tests -------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(20))
def test_circular_points_on_iac(seed):
    rng = np.random.default_rng(seed)
    R, t = protocol_pose(rng)
    mJ = imaged_circular_point(K_BOOK, R, t)
    Th = g.iac_from_K(K_BOOK)
    assert abs(mJ @ Th @ mJ) < TOL["identity"]
    assert abs(mJ.conj() @ Th @ mJ.conj()) < TOL["identity"]
    assert np.abs(g.circular_point_rows(mJ) @ np.array(
        [Th[0, 0], Th[0, 1], Th[1, 1], Th[0, 2], Th[1, 2], Th[2, 2]])).max() < TOL["identity"]


@SETTINGS
@given(
    fu=st.floats(200, 5000),
    aspect=st.floats(0.5, 2.0),
    skew=st.floats(-20, 20),
    u0=st.floats(-500, 2000),
    v0=st.floats(-500, 2000),
    seed=st.integers(0, 2**32 - 1),
)
def test_circular_points_on_iac_property(fu, aspect, skew, u0, v0, seed):
    """Random K and random spec 0.7 poses: the identity, then Cholesky and closed form agree."""
    K = np.array([[fu, skew, u0], [0, fu * aspect, v0], [0, 0, 1.0]])
    rng = np.random.default_rng(seed)
    Th = g.iac_from_K(K)
    for _ in range(3):
        mJ = imaged_circular_point(K, *protocol_pose(rng))
        assert abs(mJ @ Th @ mJ) < TOL["identity"]
    assert _rel_err(g.K_from_iac(Th), K) < TOL["cholesky_rel"]
    assert _rel_err(g.K_from_iac_closed_form(Th), K) < TOL["closed_vs_cholesky_rel"]


@pytest.mark.parametrize(
    "K",
    [K_BOOK, np.diag([1000.0, 900.0, 1.0]), np.array([[1215.3, 0, 299.1], [0, 1180.6, 224.2], [0, 0, 1.0]]),
     np.array([[3.2, -0.01, 0.1], [0, 2.9, -0.05], [0, 0, 1.0]])],
)
def test_cholesky_and_closed_form(K):
    Th = g.iac_from_K(K)
    Kc = g.K_from_iac(Th)
    Kz = g.K_from_iac_closed_form(Th)
    assert _rel_err(Kc, K) < TOL["cholesky_rel"]
    assert _rel_err(Kz, Kc) < TOL["closed_vs_cholesky_rel"]
    # any positive scale and either sign of Theta give the same K
    for k in (-1.0, 1e-8, 1e8):
        assert _rel_err(g.K_from_iac(k * Th), K) < TOL["cholesky_rel"]
        assert _rel_err(g.K_from_iac_closed_form(k * Th), K) < TOL["closed_vs_cholesky_rel"]


def test_K_from_iac_not_positive_definite():
    with pytest.raises(DegenerateInputError):
        g.K_from_iac(np.diag([1.0, -1.0, 1.0]))


# -- solve_iac ----------------------------------------------------------------------------------


@pytest.mark.parametrize("n_views", [3, 5, 10])
@pytest.mark.parametrize("seed", range(3))
def test_solve_iac_full_model_exact(n_views, seed):
    rng = np.random.default_rng(seed)
    rows = rows_for(K_BOOK, [protocol_pose(rng) for _ in range(n_views)])
    sol = g.solve_iac(rows)
    assert abs(np.linalg.norm(sol.Theta) - 1) < TOL["unit"]
    assert np.all(np.linalg.eigvalsh(sol.Theta) > 0)
    assert sol.singular_values[-1] < 1e-12
    assert sol.gap > 1e-4
    assert _entry_err(g.K_from_iac(sol.Theta), K_BOOK) < TOL["solve_rel"]


@pytest.mark.parametrize(
    ("options", "K", "n_views"),
    [
        ({"zero_skew": True}, np.array([[1000, 0, 200], [0, 900, 100], [0, 0, 1.0]]), 2),
        ({"zero_skew": True}, np.array([[1000, 0, 200], [0, 900, 100], [0, 0, 1.0]]), 6),
        ({"square_pixels": True}, np.array([[950, 0, 310], [0, 950, 240], [0, 0, 1.0]]), 2),
        ({"centred": True}, np.diag([1000.0, 900.0, 1.0]), 1),
        ({"centred": True}, np.diag([1000.0, 900.0, 1.0]), 4),
    ],
)
def test_solve_iac_reduced_models_exact(options, K, n_views):
    rng = np.random.default_rng(21)
    rows = rows_for(K, [protocol_pose(rng) for _ in range(n_views)])
    sol = g.solve_iac(rows, **options)
    Kh = g.K_from_iac(sol.Theta)
    assert _entry_err(Kh, K) < TOL["solve_rel"]
    assert abs(sol.Theta[0, 1]) < 1e-15  # the constrained entries are exactly zero
    if options.get("centred"):
        assert abs(sol.Theta[0, 2]) < 1e-15
        assert abs(sol.Theta[1, 2]) < 1e-15
        # spec 0.4: fu = sqrt(t33 / t11), fv = sqrt(t33 / t22)
        assert np.sqrt(sol.Theta[2, 2] / sol.Theta[0, 0]) == pytest.approx(K[0, 0], rel=TOL["solve_rel"])
        assert np.sqrt(sol.Theta[2, 2] / sol.Theta[1, 1]) == pytest.approx(K[1, 1], rel=TOL["solve_rel"])
    if options.get("square_pixels"):
        assert sol.Theta[0, 0] == sol.Theta[1, 1]


def test_solve_iac_zero_skew_needs_model():
    """With the true skew of 2 px the zero-skew model cannot be exact; the full model is."""
    rng = np.random.default_rng(5)
    rows = rows_for(K_BOOK, [protocol_pose(rng) for _ in range(6)])
    full = g.K_from_iac(g.solve_iac(rows).Theta)
    zs = g.K_from_iac(g.solve_iac(rows, zero_skew=True).Theta)
    assert _entry_err(full, K_BOOK) < TOL["solve_rel"]
    assert _entry_err(zs, K_BOOK) > 1e-6


@pytest.mark.parametrize(
    ("options", "n_views"),
    [({}, 1), ({}, 2), ({"zero_skew": True}, 1), ({"square_pixels": True}, 1), ({"centred": True}, 0)],
)
def test_solve_iac_too_few_rows(options, n_views):
    rng = np.random.default_rng(6)
    rows = rows_for(K_BOOK, [protocol_pose(rng) for _ in range(n_views)]) if n_views else np.zeros((0, 6))
    if n_views == 2 and not options:
        rows = rows[:3]  # 3 rows for 5 degrees of freedom
    with pytest.raises(DegenerateInputError):
        g.solve_iac(rows, **options)


def _fronto_parallel_pose(rng):
    R = _Rz(rng.uniform(0, 2 * np.pi)) @ np.diag([1.0, -1.0, -1.0])
    C = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(8, 12)])
    return R, -R @ C


@pytest.mark.parametrize("options", [{}, {"zero_skew": True}])
def test_solve_iac_fronto_parallel_rank_deficient(options):
    """Spec 0.6: fronto-parallel views have m_J[2] = 0 and give rank 2, however many views."""
    rng = np.random.default_rng(7)
    poses = [_fronto_parallel_pose(rng) for _ in range(5)]
    rows = rows_for(K_BOOK, poses)
    assert np.abs(np.array([imaged_circular_point(K_BOOK, *p)[2] for p in poses])).max() < 1e-15
    assert np.linalg.matrix_rank(rows, tol=1e-9) == 2
    with pytest.raises(DegenerateInputError):
        g.solve_iac(rows, **options)


@pytest.mark.parametrize("motion", ["translation", "rotation_about_normal", "both"])
def test_solve_iac_parallel_planes(motion):
    """Spec 0.6: parallel pattern planes give the same circular-point images: rank stays 2."""
    rng = np.random.default_rng(8)
    R0, t0 = protocol_pose(rng)
    poses = []
    for _ in range(6):
        R = R0 @ _Rz(rng.uniform(0, 2 * np.pi)) if motion != "translation" else R0
        t = t0 + rng.uniform(-2, 2, 3) if motion != "rotation_about_normal" else t0
        poses.append((R, t))
    rows = rows_for(K_BOOK, poses)
    assert np.linalg.matrix_rank(rows, tol=1e-9) == 2
    with pytest.raises(DegenerateInputError):
        g.solve_iac(rows)


def test_solve_iac_tilt_about_one_axis_not_degenerate():
    """Spec 0.6: tilting only about the camera x axis still gives rank 5 for a general K."""
    poses = []
    for tilt in np.radians([20.0, 35.0, 50.0, -40.0]):
        R = g.rotation_about(np.array([1.0, 0.0, 0.0]), tilt) @ np.diag([1.0, -1.0, -1.0])
        poses.append((R, np.array([0.3, -0.2, 10.0])))
    rows = rows_for(K_BOOK, poses)
    assert np.linalg.matrix_rank(rows, tol=1e-9) == 5
    assert _entry_err(g.K_from_iac(g.solve_iac(rows).Theta), K_BOOK) < TOL["solve_rel"]


def test_solve_iac_not_positive_definite():
    """Rows whose exact null vector is an indefinite Theta are rejected, not returned."""
    rng = np.random.default_rng(9)
    theta = np.array([1.0, 0.0, -1.0, 0.0, 0.0, 0.5])  # diag(1, -1, 0.5): indefinite, trace > 0
    A = rng.normal(size=(8, 6))
    A -= np.outer(A @ theta, theta) / (theta @ theta)
    with pytest.raises(DegenerateInputError):
        g.solve_iac(A)


def test_solve_iac_orthogonality_rows():
    """Spec 0.3: v(m_v, m_v') rows of orthogonal vanishing directions (3 orthogonal pairs per
    view) calibrate the same IAC."""
    rng = np.random.default_rng(10)
    rows = []
    for _ in range(3):
        R, _ = protocol_pose(rng)
        V = (K_BOOK @ R).T  # vanishing points K R e_i of the three world axes, one per row
        for i, j in ((0, 1), (1, 2), (0, 2)):
            rows.append(g.v_row(g.unit(V[i]), g.unit(V[j])))
    sol = g.solve_iac(np.array(rows))
    assert _entry_err(g.K_from_iac(sol.Theta), K_BOOK) < TOL["solve_rel"]
