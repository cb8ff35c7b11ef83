"""The book's linear polygon (dodecagon) calibration, Zhang & Li 3.2: spec 2.6 unit checks, the
one-view check and the noise sweep on exact projected vertices (spec 0.7 pose protocol).

Run with ``pytest -s`` to see the measured mean errors of the sweep.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from labtool import geometry as g
from labtool.calib.polygon import image_normaliser, linear_polygon_calibration, polygon_circular_points
from labtool.calib.views import PolygonView
from labtool.errors import DegenerateInputError, ShapeError
from labtool.patterns.dodecagon import regular_polygon_vertices
from labtool.sim.protocols import spec_protocol_pose

K_BOOK = np.array([[1000.0, 2.0, 200.0], [0.0, 900.0, 100.0], [0.0, 0.0, 1.0]])  # spec 0.7
K_CENTRED = np.diag([1000.0, 900.0, 1.0])  # spec 2.6 one-view check
RADIUS = 3.0  # circumradius of the dodecagon (spec 0.7: the outer circle has r = 3)
SEED = 20240

TOL = {
    "direction": 1e-12,  # vanishing line vs H^-T e3, m_J vs h1 +- j h2 (normalised cross products)
    "ellipse": 1e-10,  # fitted conic vs the image of the circumcircle (unit Frobenius)
    "K_rel": 1e-6,  # 3 noise-free views: max |K - K_true| / |K_true|  (spec 2.6; [S] ~1e-10 absolute)
    "K_abs_px": 1e-8,  # ... in absolute terms (measured ~3e-12 px)
    "size_invariance_rel": 1e-9,  # noise-free K for different image sizes passed to the normaliser
    "one_view_rel": 1e-9,  # centred 2-unknown model from one view: fu, fv
    "sweep_abs_px": 15.0,  # spec 2.6 acceptance at sigma = 1.5: each mean error <= 15 px
    "sweep_ref_factor": 1.5,  # each mean error <= 1.5 x the [S] reference at its sigma
    "sweep_exact_px": 1e-9,  # sigma = 0: exact
    "linear_ratio": (2.0, 4.0),  # mean error at 1.5 / at 0.5 (linear growth would give 3)
    "sides_ref_factor": 1.5,  # sides check: mean fu error <= 1.5 x the [S] reference
}

# [S] reference mean absolute errors (px), fu / fv / s / u0 / v0, spec 2.6
SWEEP_REFERENCE = {0.5: (2.8, 2.5, 1.3, 1.9, 1.7), 1.5: (8.3, 7.5, 4.0, 6.2, 5.1)}
SIDES_REFERENCE = {6: 6.8, 8: 6.3, 12: 6.0, 16: 4.8, 24: 4.3}  # sigma = 1, fu, 100 runs
PARAMS = ("fu", "fv", "s", "u0", "v0")


# -- the synthetic-view protocol (spec 0.7 / 2.6) -------------------------------------------------


def protocol_pose(rng) -> tuple[np.ndarray, np.ndarray]:
    return spec_protocol_pose(rng)


def project_polygon(K, R, t, phase, n_sides=12) -> tuple[np.ndarray, np.ndarray]:
    """Exact image vertices (n, 2) of the regular polygon and ``H = K [r1 r2 t]``."""
    V = regular_polygon_vertices(RADIUS, n_sides, phase)
    H = K @ np.c_[R[:, 0], R[:, 1], t]
    m = np.c_[V, np.ones(n_sides)] @ H.T
    return m[:, :2] / m[:, 2:], H


def random_view(rng, K=K_BOOK, sigma=0.0, n_sides=12):
    R, t = protocol_pose(rng)
    uv, H = project_polygon(K, R, t, rng.uniform(0, 2 * np.pi), n_sides)
    return uv + sigma * rng.standard_normal(uv.shape), H


def errors(K) -> np.ndarray:
    """|fu - 1000|, |fv - 900|, |s - 2|, |u0 - 200|, |v0 - 100| (spec 0.7 metrics)."""
    return np.abs(np.array([K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2]]) - [1000, 900, 2, 200, 100])


def _cross_err(a, b) -> float:
    return float(np.linalg.norm(np.cross(g.unit(a), g.unit(b))))


# -- polygon_circular_points ----------------------------------------------------------------------


def test_circular_points_output_shapes():
    uv, _ = random_view(np.random.default_rng(0))
    cp = polygon_circular_points(uv)
    assert cp.vanishing_line.shape == (3,)
    assert abs(np.linalg.norm(cp.vanishing_line) - 1) < 1e-14
    assert cp.ellipse.shape == (3, 3)
    assert cp.m_J.shape == (3,)
    assert np.iscomplexobj(cp.m_J)


@pytest.mark.parametrize("n", [4, 5, 7, 13])
def test_circular_points_needs_even_2n_gon(n):
    with pytest.raises(DegenerateInputError):
        polygon_circular_points(np.random.default_rng(n).normal(size=(n, 2)))


def test_circular_points_shape_guards():
    with pytest.raises(ShapeError):
        polygon_circular_points(np.ones((12, 3)))


@pytest.mark.parametrize("seed", range(8))
def test_vanishing_line_noise_free(seed):
    """Spec 2.6: the recovered l_v equals H^-T (0, 0, 1) (direction error < 1e-12), in pixels and
    in the normalised coordinates the calibration works in."""
    uv, H = random_view(np.random.default_rng(seed))
    cp = polygon_circular_points(uv)
    assert _cross_err(cp.vanishing_line, np.linalg.inv(H).T @ [0, 0, 1.0]) < TOL["direction"]
    T = image_normaliser((400, 200))
    cpn = polygon_circular_points(g.apply_homography(T, uv))
    assert _cross_err(cpn.vanishing_line, np.linalg.inv(T @ H).T @ [0, 0, 1.0]) < TOL["direction"]


@pytest.mark.parametrize("seed", range(8))
def test_imaged_circular_point_noise_free(seed):
    """Spec 2.6: m_J is parallel to h1 + j h2 or h1 - j h2 (normalised cross product < 1e-12), and
    the vertex conic is the image of the circumcircle."""
    uv, H = random_view(np.random.default_rng(seed))
    cp = polygon_circular_points(uv)
    h = H[:, 0] + 1j * H[:, 1]
    assert min(_cross_err(cp.m_J, h), _cross_err(cp.m_J, h.conj())) < TOL["direction"]
    Hi = np.linalg.inv(H)
    E_true = g.normalise_conic(Hi.T @ np.diag([1.0, 1.0, -(RADIUS**2)]) @ Hi)
    assert np.abs(cp.ellipse - E_true).max() < TOL["ellipse"]
    Th = g.iac_from_K(K_BOOK)
    assert abs(cp.m_J @ Th @ cp.m_J) < TOL["direction"]


def test_circular_points_independent_of_order():
    """Vertices in either cyclic direction and from any start give the same pair (spec 2.2)."""
    uv, H = random_view(np.random.default_rng(3))
    h = H[:, 0] + 1j * H[:, 1]
    for V in (uv[::-1], np.roll(uv, 5, axis=0), np.roll(uv[::-1], -2, axis=0)):
        m = polygon_circular_points(V).m_J
        assert min(_cross_err(m, h), _cross_err(m, h.conj())) < TOL["direction"]


# -- image_normaliser --------------------------------------------------------------------------------


@pytest.mark.parametrize("size", [(400, 200), (1280, 960), (960, 1280), (1, 1)])
def test_image_normaliser(size):
    w, h = size
    T = image_normaliser(size)
    assert T.shape == (3, 3)
    assert T @ [(w - 1) / 2, (h - 1) / 2, 1] == pytest.approx([0, 0, 1], abs=1e-15)
    assert T[0, 0] == T[1, 1] == pytest.approx(2.0 / max(w, h))
    assert T[0, 1] == T[1, 0] == 0.0  # a similarity: zero skew and square pixels are kept
    Kn = T @ np.array([[1000.0, 0, 200], [0, 1000.0, 100], [0, 0, 1]])
    assert Kn[0, 1] == 0.0
    assert Kn[0, 0] == Kn[1, 1]


# -- linear_polygon_calibration: noise-free --------------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_three_views_recover_K(seed):
    """Spec 2.6: 3 views recover K to < 1e-6 relative with the full 5-parameter model; the result
    does not depend on the image size given to the coordinate normaliser."""
    rng = np.random.default_rng(seed)
    views = [PolygonView(f"v{i}", random_view(rng)[0]) for i in range(3)]
    Ks = {}
    for size in [(400, 200), (1280, 960), (100, 100), (4000, 3000)]:
        K, reports = linear_polygon_calibration(views, size, zero_skew=False)
        assert K.shape == (3, 3)
        assert [r.used for r in reports] == [True] * 3
        assert np.abs(K - K_BOOK).max() / np.abs(K_BOOK).max() < TOL["K_rel"]
        assert np.abs(K - K_BOOK).max() < TOL["K_abs_px"]
        Ks[size] = K
    for K in Ks.values():
        assert np.abs(K - Ks[(400, 200)]).max() / np.abs(K_BOOK).max() < TOL["size_invariance_rel"]


def test_two_views_zero_skew_model():
    """Spec 0.5: with s = 0 two views suffice (the default ``zero_skew=True``)."""
    K0 = np.array([[1000.0, 0.0, 200.0], [0.0, 900.0, 100.0], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng(4)
    views = [PolygonView(f"v{i}", random_view(rng, K0)[0]) for i in range(2)]
    K, _ = linear_polygon_calibration(views, (400, 200))
    assert K[0, 1] == 0.0
    assert np.abs(K - K0).max() / np.abs(K0).max() < TOL["K_rel"]


def test_two_views_full_model_too_few():
    rng = np.random.default_rng(5)
    views = [PolygonView(f"v{i}", random_view(rng)[0]) for i in range(2)]
    with pytest.raises(DegenerateInputError):
        linear_polygon_calibration(views, (400, 200), zero_skew=False)


def _fronto_parallel_view(rng, name):
    psi = rng.uniform(0, 2 * np.pi)
    Rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1.0]])
    R = Rz @ np.diag([1.0, -1.0, -1.0])
    C = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), 10.0])
    return PolygonView(name, project_polygon(K_BOOK, R, -R @ C, rng.uniform(0, 2 * np.pi))[0])


def test_fronto_parallel_view_left_out_with_reason():
    rng = np.random.default_rng(6)
    views = [PolygonView(f"v{i}", random_view(rng)[0]) for i in range(3)]
    views.insert(1, _fronto_parallel_view(rng, "flat"))
    K, reports = linear_polygon_calibration(views, (400, 200), zero_skew=False)
    assert [r.used for r in reports] == [True, False, True, True]
    assert "fronto-parallel" in reports[1].reason
    assert np.abs(K - K_BOOK).max() / np.abs(K_BOOK).max() < TOL["K_rel"]


def test_only_fronto_parallel_views_degenerate():
    rng = np.random.default_rng(7)
    views = [_fronto_parallel_view(rng, f"flat{i}") for i in range(4)]
    with pytest.raises(DegenerateInputError):
        linear_polygon_calibration(views, (400, 200), zero_skew=False)


def test_one_view_centred_two_unknowns():
    """Spec 2.6 one-view check [B claim]: K = diag(1000, 900, 1) in centred coordinates, one view,
    the 2-unknown model gives fu, fv exactly."""
    for seed in range(5):
        uv, _ = random_view(np.random.default_rng(seed), K_CENTRED)
        rows = g.circular_point_rows(polygon_circular_points(uv).m_J)
        assert rows.shape == (2, 6)
        sol = g.solve_iac(rows, centred=True)
        fu = np.sqrt(sol.Theta[2, 2] / sol.Theta[0, 0])
        fv = np.sqrt(sol.Theta[2, 2] / sol.Theta[1, 1])
        assert fu == pytest.approx(1000.0, rel=TOL["one_view_rel"])
        assert fv == pytest.approx(900.0, rel=TOL["one_view_rel"])
        assert np.abs(g.K_from_iac(sol.Theta) - K_CENTRED).max() / 1000.0 < TOL["one_view_rel"]


# -- noise sweep (spec 2.6) ------------------------------------------------------------------------------


SWEEP_SIZES = [(400, 200), (1280, 960)]


@pytest.fixture(scope="module")
def sweep() -> dict:
    """Mean absolute errors over 50 runs of 10 fresh views, for sigma in {0, 0.5, 1.5} px.

    The same seed (same poses and the same standard-normal draws, scaled by sigma) is used at every
    sigma and image size, so the growth with sigma is not blurred by sampling noise.
    """
    out = {}
    for size in SWEEP_SIZES:
        for sigma in (0.0, 0.5, 1.5):
            rng = np.random.default_rng(SEED)
            errs, failures = [], 0
            for run in range(50):
                views = [PolygonView(f"r{run}v{i}", random_view(rng, sigma=sigma)[0]) for i in range(10)]
                try:
                    K, reports = linear_polygon_calibration(views, size, zero_skew=False)
                except DegenerateInputError:
                    failures += 1
                    continue
                failures += sum(not r.used for r in reports)
                errs.append(errors(K))
            mean = np.mean(errs, axis=0)
            out[size, sigma] = (mean, failures)
            print(f"\nnoise sweep, image_size {size}, sigma {sigma}: mean |error| "
                  + ", ".join(f"{p} {e:.3g}" for p, e in zip(PARAMS, mean, strict=True))
                  + f" px; failures {failures}")
    return out


@pytest.mark.parametrize("size", SWEEP_SIZES)
def test_sweep_noise_free_exact(sweep, size):
    mean, failures = sweep[size, 0.0]
    assert failures == 0
    assert mean.max() < TOL["sweep_exact_px"]  # measured ~5e-13 px


@pytest.mark.parametrize("size", SWEEP_SIZES)
@pytest.mark.parametrize("sigma", [0.5, 1.5])
def test_sweep_accuracy(sweep, size, sigma):
    """Spec 2.6 acceptance: no failures in 50 runs; at sigma = 1.5 each mean error <= 15 px; and
    each within 1.5x of the [S] reference at its sigma.

    Measured (seed 20240, 50 runs x 10 views), fu / fv / s / u0 / v0 px:
      (400, 200):  sigma 0.5: 2.32 / 2.02 / 1.33 / 1.89 / 1.74;  sigma 1.5: 6.89 / 6.03 / 3.99 / 5.63 / 5.23
      (1280, 960): sigma 0.5: 2.08 / 1.95 / 1.28 / 1.94 / 1.64;  sigma 1.5: 6.39 / 6.12 / 3.84 / 5.94 / 4.89
    ([S] reference: 2.8 / 2.5 / 1.3 / 1.9 / 1.7 and 8.3 / 7.5 / 4.0 / 6.2 / 5.1; failures: 0.)
    """
    mean, failures = sweep[size, sigma]
    assert failures == 0
    if sigma == 1.5:
        # measured: largest 6.89 px (fu, 400x200), 6.39 px (fu, 1280x960)
        assert np.all(mean <= TOL["sweep_abs_px"]), dict(zip(PARAMS, mean, strict=True))
    ref = np.array(SWEEP_REFERENCE[sigma])
    # measured: largest ratio to the reference 1.02 (s at sigma 0.5, 400x200)
    assert np.all(mean <= TOL["sweep_ref_factor"] * ref), dict(zip(PARAMS, mean, strict=True))


@pytest.mark.parametrize("size", SWEEP_SIZES)
def test_sweep_errors_grow_linearly(sweep, size):
    """Spec 2.6: errors grow roughly linearly with sigma (measured ratios 1.5 / 0.5: 2.97-3.14)."""
    lo, _ = sweep[size, 0.5]
    hi, _ = sweep[size, 1.5]
    ratio = hi / lo
    assert np.all(hi > lo)
    assert np.all((ratio > TOL["linear_ratio"][0]) & (ratio < TOL["linear_ratio"][1])), ratio


def test_sides_check():
    """Spec 2.6 sides check [S, qualitative]: at sigma = 1, the mean fu error over 100 runs of 10
    views decreases with the number of sides.

    Measured (seed 20241): 6 sides 5.58, 8: 5.36, 12: 5.26, 16: 4.39, 24: 3.43 px
    ([S] reference 6.8, 6.3, 6.0, 4.8, 4.3).
    """
    means = {}
    for n_sides in SIDES_REFERENCE:
        rng = np.random.default_rng(SEED + 1)
        e = []
        for _ in range(100):
            views = [PolygonView(f"v{i}", random_view(rng, sigma=1.0, n_sides=n_sides)[0]) for i in range(10)]
            K, _ = linear_polygon_calibration(views, (400, 200), zero_skew=False)
            e.append(abs(K[0, 0] - 1000.0))
        means[n_sides] = float(np.mean(e))
    print("\nsides check, sigma 1.0, mean |fu error| px: "
          + ", ".join(f"{n}: {m:.3g}" for n, m in means.items()))
    values = list(means.values())
    assert all(a > b for a, b in itertools.pairwise(values)), means
    for n_sides, m in means.items():
        assert m <= TOL["sides_ref_factor"] * SIDES_REFERENCE[n_sides], (n_sides, m)
