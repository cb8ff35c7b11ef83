"""Noise-free exactness of each stage and the paper's simulation protocol (spec §8, §9).

Error definitions (spec §8): for the rotation vector r (rad) and the translation T (mm) of the
display, ``e_r = 100 ||r_est - r|| / ||r||`` and ``e_T = 100 ||T_est - T|| / ||T||`` (percent).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from labtool.geometry import R_from_rvec, fit_line, rvec_from_R, sampson_distance
from labtool.mirror import AmbiguityUnresolved, InconsistentGeometry, NotAnEllipse, SolveOptions
from labtool.mirror.plane import (
    PlaneCandidate,
    circle_image_conic,
    circle_pose_candidates,
    disambiguate,
    fit_rim_conic,
    orthogonality,
    refine_plane,
)
from labtool.mirror.pnp import (
    check_reflection,
    householder,
    planar_pnp,
    project_pinhole,
    project_through_mirror,
    reflect_pose,
    virtual_pose,
)
from labtool.mirror.solve import estimate_mirror_plane, solve_from_features
from labtool.sim.mirror_rig import (
    PROTOCOL_K,
    MirrorRig,
    bisector_normal,
    cross_segments,
    mirror_correspondences,
    protocol_camera,
    random_protocol_rig,
    reference_rig,
    rig_is_valid,
    rim_points,
    synthetic_features,
)

K = PROTOCOL_K
POSES = range(5)


def _pct(est: np.ndarray, true: np.ndarray) -> float:
    return float(100 * np.linalg.norm(est - true) / np.linalg.norm(true))


def _solve(rig: MirrorRig, f, **opts):
    return solve_from_features(
        rig.camera,
        f.outer_px,
        f.inner_px,
        f.line_px,
        f.display_px,
        f.image_px,
        rig.radii,
        rig.pitch_mm,
        SolveOptions(**opts),
    )


@pytest.mark.parametrize("pose", POSES)
def test_circle_pose_closed_form(pose):
    """DM-1: one candidate is the true plane to 1e-9; both reproject onto E1; n.C = d."""
    rig = reference_rig(pose)
    E1 = circle_image_conic(K, rig.n, rig.C, 50.0)
    cands = circle_pose_candidates(E1, K, 50.0)
    assert len(cands) == 2
    err = [max(np.linalg.norm(c.n - rig.n), np.linalg.norm(c.C - rig.C)) for c in cands]
    assert min(err) <= 1e-9
    t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    for c in cands:
        assert abs(np.linalg.norm(c.n) - 1) < 1e-12 and abs(c.n @ c.C - c.d) < 1e-9 and c.d > 0
        assert c.C[2] > 0 and c.n @ c.C > 0  # in front of the camera, normal away from it
        a = np.cross(c.n, [1.0, 0, 0])
        a /= np.linalg.norm(a)
        b = np.cross(c.n, a)
        X = c.C + 50.0 * (np.cos(t)[:, None] * a + np.sin(t)[:, None] * b)
        assert np.max(np.abs(sampson_distance(E1, project_pinhole(K, X)))) <= 1e-9


def test_false_candidate_of_pose_1_is_the_spec_value():
    rig = reference_rig(0)
    cands = circle_pose_candidates(circle_image_conic(K, rig.n, rig.C, 50.0), K, 50.0)
    false = min(cands, key=lambda c: c.n @ rig.n)
    assert np.allclose(false.n, [0.111424, 0.516065, 0.849271], atol=1e-6)
    assert np.allclose(false.C, [-22.130, 3.587, 329.996], atol=1e-3)
    assert np.degrees(np.arccos(false.n @ rig.n)) == pytest.approx(63.4, abs=0.1)


def test_frontal_view_gives_one_candidate_and_wrong_conics_raise():
    E = circle_image_conic(K, np.array([0, 0, 1.0]), np.array([0, 0, 300.0]), 50.0)
    (c,) = circle_pose_candidates(E, K, 50.0)
    assert np.allclose(c.n, [0, 0, 1], atol=1e-9) and c.d == pytest.approx(300.0, abs=1e-9)
    hyperbola = np.diag([1.0, -1.0, -100.0])
    with pytest.raises(NotAnEllipse):
        circle_pose_candidates(hyperbola, K, 50.0)
    imaginary = np.diag([1.0, 1.0, 100.0])  # no real points
    with pytest.raises(NotAnEllipse):
        circle_pose_candidates(imaginary, K, 50.0)


@pytest.mark.parametrize("pose", POSES)
def test_disambiguation_noise_free(pose):
    """DM-2: true kappa <= 1e-12, false kappa >= 0.1, the true candidate is chosen."""
    rig = reference_rig(pose)
    f = synthetic_features(rig, np.random.default_rng(0))
    cands = circle_pose_candidates(fit_rim_conic(f.outer_px), K, 50.0)
    L = np.array([fit_line(p) for p in f.line_px])
    dis = disambiguate(K, cands, L)
    chosen = cands[dis.index]
    assert np.linalg.norm(chosen.n - rig.n) < 1e-9
    assert dis.kappas[dis.index] <= 1e-12
    assert dis.kappas[1 - dis.index] >= 0.1


@pytest.mark.parametrize("pose", POSES)
def test_end_to_end_noise_free(pose):
    """DM-3 with the plane exact to 1e-9 after refinement (both rims, inner only, none)."""
    rig = reference_rig(pose)
    f = synthetic_features(rig, np.random.default_rng(0))
    r_true = rvec_from_R(rig.R_display)
    for mode in ("both", "inner", None):
        res = _solve(rig, f, refine=mode)
        assert np.linalg.norm(res.plane.n - rig.n) <= 1e-9 and np.linalg.norm(res.plane.C - rig.C) <= 1e-9
        assert abs(res.plane.d - rig.d) <= 1e-9
        assert np.linalg.norm(res.rvec - r_true) <= 1e-9
        assert np.linalg.norm(res.T - rig.T_display) <= 1e-9
        assert np.linalg.det(res.R) == pytest.approx(1.0, abs=1e-12)
        assert np.linalg.det(res.R_virtual) == pytest.approx(-1.0, abs=1e-12)
        assert res.rms_px < 1e-8 and res.n_outliers == 0
    assert res.n_correspondences == len(f.display_px) >= 1882


def test_refinement_on_conics_is_exact_and_moves_a_perturbed_start_back():
    rig = reference_rig(0)
    E1 = circle_image_conic(K, rig.n, rig.C, 50.0)
    E2 = circle_image_conic(K, rig.n, rig.C, 20.0)
    n0 = rig.n + np.array([0.01, -0.005, 0.0])
    n0 /= np.linalg.norm(n0)
    start = PlaneCandidate(n0, rig.C + np.array([0.5, -0.3, 1.0]), 0.0)
    for kw in (
        {"E_outer": E1, "E_inner": E2},
        {"outer_points": rim_points(rig, 0), "inner_points": rim_points(rig, 1)},
    ):
        ref = refine_plane(K, start, (50.0, 20.0), mode="both", **kw)
        assert np.linalg.norm(ref.n - rig.n) < 1e-9 and np.linalg.norm(ref.C - rig.C) < 1e-9
        assert ref.rms_px < 1e-9


def test_reflection_formulas():
    """Eqs. 39-40 with n away from the camera and d = n.C; sign invariance; H^2 = I."""
    rig = reference_rig(0)
    n, d = rig.n, rig.d
    H = householder(n)
    assert np.allclose(H @ H, np.eye(3), atol=1e-15) and np.allclose(H @ n, -n)
    assert np.linalg.det(H) == pytest.approx(-1.0)
    R_v = H @ rig.R_display
    T_v = H @ rig.T_display + 2 * d * n
    for nn, dd in ((n, d), (-n, -d)):
        R, T = reflect_pose(R_v, T_v, nn, dd)
        assert np.allclose(R, rig.R_display, atol=1e-14) and np.allclose(T, rig.T_display, atol=1e-12)
    # the virtual display point is the mirror image of the real one (X_v = H X_r + 2 d n)
    X = rig.display_points(np.array([[100.0, 50.0], [1000.0, 700.0]]))
    Xv = np.c_[[100.0, 1000.0], [50.0, 700.0], [0, 0]] * rig.pitch_mm @ R_v.T + T_v
    assert np.allclose(Xv, X @ H.T + 2 * d * n, atol=1e-12)
    mid = 0.5 * (X + Xv)
    assert np.allclose(mid @ n, d, atol=1e-12)  # the mirror plane bisects them


def test_pnp_on_the_left_handed_virtual_display():
    """Planar PnP returns a proper rotation whose flip diag(1, 1, -1) is the improper R_v."""
    rig = reference_rig(0)
    mn, uv = mirror_correspondences(rig, step=16)
    xy = mn * rig.pitch_mm
    H = householder(rig.n)
    R_v = H @ rig.R_display
    T_v = H @ rig.T_display + 2 * rig.d * rig.n
    assert np.linalg.det(R_v) == pytest.approx(-1.0)
    assert np.allclose(project_pinhole(K, np.c_[xy, np.zeros(len(xy))] @ R_v.T + T_v), uv, atol=1e-9)
    pose = planar_pnp(K, xy, uv)
    assert np.linalg.det(pose.R) == pytest.approx(1.0)
    Rv_est, Tv_est = virtual_pose(pose.R, pose.t)
    assert np.allclose(Rv_est, R_v, atol=1e-9) and np.allclose(Tv_est, T_v, atol=1e-9)
    assert np.allclose(pose.R[:, :2], R_v[:, :2], atol=1e-9) and np.allclose(
        pose.R[:, 2], -R_v[:, 2], atol=1e-9
    )
    assert pose.rms_px < 1e-9


def test_handedness_and_sign_errors_are_caught():
    """DM-5: an unflipped PnP rotation, a mis-signed Eq. 40 and a camera-facing normal with a
    positive d are all rejected."""
    rig = reference_rig(0)
    mn, uv = mirror_correspondences(rig, step=16)
    xy = mn * rig.pitch_mm
    pose = planar_pnp(K, xy, uv)
    n, d, C = rig.n, rig.d, rig.C
    with pytest.raises(InconsistentGeometry, match="det"):
        reflect_pose(pose.R, pose.t, n, d)  # R~ used directly: det R = -1
    R_v, T_v = virtual_pose(pose.R, pose.t)
    R, T = reflect_pose(R_v, T_v, n, d)
    X = np.c_[xy, np.zeros(len(xy))]
    assert check_reflection(K, R, T, n, C, d, X, uv, pose.rms_px) < 1e-9
    T_bad = householder(n) @ T_v - 2 * d * n  # Eq. 40 with the wrong sign: shifted by 4 d n
    assert np.linalg.norm(T_bad - T) == pytest.approx(4 * d, rel=1e-9)
    with pytest.raises(InconsistentGeometry, match="reprojection"):
        check_reflection(K, R, T_bad, n, C, d, X, uv, pose.rms_px)
    R_f, T_f = reflect_pose(R_v, T_v, -n, d)  # camera-facing n with a positive d
    assert np.linalg.norm(T_f - rig.T_display) > 1000  # 1.12 m in the reference scene
    with pytest.raises(InconsistentGeometry):
        check_reflection(K, R_f, T_f, -n, C, d, X, uv, pose.rms_px)
    # the full-model projection equals the virtual-display projection
    assert np.allclose(project_through_mirror(K, R, T, n, d, X), uv, atol=1e-9)


def test_index_base_one_shifts_T_by_one_pixel():
    rig = reference_rig(2)
    f = synthetic_features(rig, np.random.default_rng(0))
    r0 = _solve(rig, f)
    r1 = _solve(rig, f, index_base=1)
    p = rig.pitch_mm
    assert np.allclose(r1.R, r0.R, atol=1e-9)
    assert np.allclose(r0.T - r1.T, r0.R @ [p, p, 0.0], atol=1e-9)
    assert np.linalg.norm(r0.R @ [p, p, 0.0]) == pytest.approx(0.373, abs=1e-3)


def _blind_free(rig: MirrorRig) -> bool:
    """The noise-free false candidate does not also make the lines orthogonal (kappa >= 0.1)."""
    f = synthetic_features(rig, np.random.default_rng(0))
    cands = circle_pose_candidates(fit_rim_conic(f.outer_px), K, rig.radii[0])
    L = np.array([fit_line(p) for p in f.line_px])
    return len(cands) == 2 and max(orthogonality(K, L, c.n) for c in cands) >= 0.1


def test_random_noise_free_scenes_are_exact_or_refused():
    """DM-4: random display pose, mirror at 250-450 mm, pose angle 5-58 deg, random line
    orientation: every scene is exact or raises AmbiguityUnresolved, never a wrong candidate."""
    rng = np.random.default_rng(4)
    exact = refused = 0
    while exact + refused < 40:
        R = R_from_rvec(rng.normal(0, 1, 3))
        C = np.array([rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(250, 450)])
        # a display 300-450 mm from the mirror, in the reflected direction, facing the mirror
        n_dir = np.array([rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8), 1.0])
        n = n_dir / np.linalg.norm(n_dir)
        c = C / np.linalg.norm(C)
        D = C + rng.uniform(300, 450) * (c - 2 * (c @ n) * n)
        z = C - D
        z /= -np.linalg.norm(z)
        x = np.cross(R[:, 0], z)
        x /= np.linalg.norm(x)
        Rd = np.column_stack([x, np.cross(z, x), z])
        T = D - Rd @ [180.3, 101.4, 0.0]
        rig = MirrorRig(
            protocol_camera(),
            Rd,
            T,
            (1366, 768),
            0.264,
            bisector_normal(C, D),
            C,
            (50.0, 20.0),
            cross_segments(rng.uniform(0, 180)),
        )
        if not 5 <= rig.pose_angle_deg <= 58 or not rig_is_valid(rig):
            continue
        f = synthetic_features(rig, rng)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = _solve(rig, f)
        except AmbiguityUnresolved:
            refused += 1
            continue
        assert np.linalg.norm(res.rvec - rvec_from_R(rig.R_display)) <= 1e-8
        assert np.linalg.norm(res.T - rig.T_display) <= 1e-8
        exact += 1
    assert exact >= 20


def test_pose_angle_warning_below_10_degrees():
    rig = reference_rig(0)
    rig.n = np.array([0.05, -0.1, 1.0]) / np.linalg.norm([0.05, -0.1, 1.0])  # 6.4 deg
    f = synthetic_features(rig, np.random.default_rng(0))
    with pytest.warns(UserWarning, match="ill-conditioned"):
        estimate_mirror_plane(
            rig.camera, f.outer_px, f.inner_px, f.line_px, rig.radii, SolveOptions(tau_sep=0.0)
        )


def test_reported_standard_deviations_match_the_scatter():
    rig = reference_rig(0)
    r_true = rvec_from_R(rig.R_display)
    errs, stds = [], []
    for seed in range(30):
        res = _solve(rig, synthetic_features(rig, np.random.default_rng(100 + seed), 0.5))
        errs.append(np.r_[res.rvec - r_true, res.T - rig.T_display])
        stds.append(np.r_[res.std["rvec_rad"], res.std["T_mm"]])
    ratio = np.std(errs, axis=0) / np.mean(stds, axis=0)
    assert np.all((ratio > 0.6) & (ratio < 1.6)), ratio


SIGMAS = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)


def test_paper_simulation_protocol():
    """The paper's §5.1 simulation, 50 random valid mirror poses, Gaussian noise on every image
    measurement (rim points, one per pixel of perimeter; 200 points per line; the image points
    of every 16th display pixel seen in the annulus).

    Scenes: K = [720 0 320; 0 720 240; 0 0 1], 640x480, display 1366x768 (p = 0.264 mm) at
    rvec (1.1014, 1.3172, 1.2185), T = (100, 100, 100) mm, radii 50/20 mm; mirror centre in
    (+-40, +-40, 260-380) mm (the span of the spec's reference poses), normal reflecting the
    camera ray to the centre onto a random point of the display, pose angle 20-58 deg, random
    line orientation except the blind one (noise-free false kappa < 0.1: the operator would be
    told to rotate the lines). The same 50 scenes at every sigma, fresh noise per sigma.
    Acceptance at sigma = 1.2 px: mean e_r < 0.3 % and mean e_T < 1 %.
    """
    rng = np.random.default_rng(2016)
    rigs = [random_protocol_rig(rng, centre_z_mm=(260.0, 380.0), accept=_blind_free) for _ in range(50)]
    r_true = rvec_from_R(rigs[0].R_display)
    table = {}
    for s in SIGMAS:
        er, et = [], []
        for rig in rigs:
            res = _solve(rig, synthetic_features(rig, rng, s))
            er.append(_pct(res.rvec, r_true))
            et.append(_pct(res.T, rig.T_display))
        table[s] = (np.mean(er), np.mean(et), np.max(er), np.max(et))
    print("\nsigma px   mean e_r %   mean e_T %   max e_r %   max e_T %   (50 scenes)")
    for s, (a, b, c, d) in table.items():
        print(f"  {s:.1f}      {a:7.3f}      {b:7.3f}     {c:7.3f}     {d:7.3f}")
    print(
        f"pose angles {min(r.pose_angle_deg for r in rigs):.1f}-{max(r.pose_angle_deg for r in rigs):.1f} deg"
    )
    mean_r = [table[s][0] for s in SIGMAS]
    mean_t = [table[s][1] for s in SIGMAS]
    assert mean_r[-1] < 0.3 and mean_t[-1] < 1.0
    assert all(v < 3.0 for v in mean_r + mean_t)  # the paper's claim at every sigma
    # the errors grow with the noise (roughly linearly)
    assert mean_r[-1] > 3 * mean_r[0] and mean_t[-1] > 3 * mean_t[0]
