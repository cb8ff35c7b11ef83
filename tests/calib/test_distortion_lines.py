"""Line-based distortion correction (Zhang & Li 3.5, spec 5): the six-parameter model with the
[R] corrections, linear vs LM solves, the iterated refit, identifiability, the look-up-table
correction, and the acceptance on a rendered extended-edge dodecagon with k1 = -0.2.

Spec 5.6 protocol: 1280 x 1024 image, centre (640, 512), rho = 640 px, an ideal dodecagon of
circumradius 150 px, 20 central and 2 x 20 outer samples per edge reaching radius 600 px.
"""

from __future__ import annotations

import numpy as np
import pytest

from labtool import geometry as g
from labtool.calib.distortion_lines import (
    BookDistortion,
    book_to_opencv,
    distortion_basis,
    fit_line_distortion,
    fit_opencv_lines,
    solve_linear,
    solve_lm,
    undistortion_maps,
)
from labtool.detect.lines import LineObservation, detect_extended_edges, lines_from_points, straightness
from labtool.errors import DegenerateInputError, InputError

CENTRE, RHO = (640.0, 512.0), 640.0
CASE_A = np.array([0.08, 0.08, 0, 0, 0, 0])
CASE_B = np.array([0.08, 0.07, 0.002, -0.001, 0.001, 0.0005])
TOL = {
    "lm_vs_linear": 1e-8,  # relative parameter agreement (spec 5.6)
    "one_pass_gain": 5.0,  # straightness reduction noise-free, one pass
    "iterated_params": 1e-3,  # k1, k2, p1 + s1, p2 + s2 after the refit iteration, noise-free
    "render_gain": 10.0,  # the issue: straightness reduced at least 10x (rendered, k1 = -0.2)
    "render_k1_rel": 0.05,  # ... and k1 within 5 % of the truth
}


def _protocol(params, sigma=0.0, rng=None, dv_variant="standard"):
    """Observations of spec 5.6, distorted by the book model ``params``."""
    model = BookDistortion(params, CENTRE, RHO, dv_variant)
    c = np.array(CENTRE)
    a = 2 * np.pi * np.arange(12) / 12
    V = c + 150.0 * np.c_[np.cos(a), np.sin(a)]
    obs = []
    for k in range(12):
        p, q = V[k], V[(k + 1) % 12]
        M, d, h = (p + q) / 2, (q - p) / np.linalg.norm(q - p), np.linalg.norm(q - p) / 2
        T = np.sqrt(600.0**2 - np.sum((M - c) ** 2))
        cen = M + np.linspace(-0.9 * h, 0.9 * h, 20)[:, None] * d
        out = M + np.r_[np.linspace(-T, -1.1 * h, 20), np.linspace(1.1 * h, T, 20)][:, None] * d
        cen, out = model.distort(cen), model.distort(out)
        if sigma > 0:
            cen, out = cen + rng.normal(0, sigma, cen.shape), out + rng.normal(0, sigma, out.shape)
        obs.append(LineObservation(cen, out, f"side{k}"))
    return obs


def _combos(m: BookDistortion) -> np.ndarray:
    return np.array(list(m.identifiable().values()))


def test_model_round_trip_and_variants():
    m = BookDistortion(CASE_B, CENTRE, RHO)
    uv = np.random.default_rng(0).uniform([0, 0], [1280, 1024], (200, 2))
    assert np.abs(m.correct(m.distort(uv)) - uv).max() < 1e-8
    # the standard and the printed dv differ only in the p2 term of dv
    xy = m.normalise(uv)
    bs, bp = distortion_basis(xy, "standard"), distortion_basis(xy, "as_printed")
    assert np.array_equal(np.delete(bs, 3, axis=1), np.delete(bp, 3, axis=1))
    x, y = xy[:, 0], xy[:, 1]
    assert np.allclose(bs[:, 3, 1], x * x + 3 * y * y) and np.allclose(bp[:, 3, 1], 3 * x * x + y * y)
    assert np.allclose(bs[:, 2, 0], 3 * x * x + y * y)  # p1 (3u^2 + v^2) in du
    assert BookDistortion.from_dict(m.to_dict()).params.tolist() == m.params.tolist()
    with pytest.raises(InputError, match="dv_variant"):
        BookDistortion(CASE_B, CENTRE, RHO, "other")


def test_linear_and_lm_agree():
    obs = _protocol(CASE_B)
    model = BookDistortion(np.zeros(6), CENTRE, RHO)
    lines = np.array([g.fit_line(model.normalise(o.central)) for o in obs])
    a = solve_linear(lines, [o.outer for o in obs], model)
    b = solve_lm(lines, [o.outer for o in obs], model)
    assert np.abs(a.params - b.params).max() < TOL["lm_vs_linear"] * np.abs(a.params).max()


@pytest.mark.parametrize("case", ["A", "B"])
def test_spec_cases_one_pass_and_iterated(case):
    truth = CASE_A if case == "A" else CASE_B
    obs = _protocol(truth)
    terms = "radial" if case == "A" else "full"
    one = fit_line_distortion(obs, CENTRE, RHO, terms=terms, iterations=1)
    it = fit_line_distortion(obs, CENTRE, RHO, terms=terms, iterations=5)
    print(
        f"case {case}: before {one.rms_before_px:.2f} px, one pass {one.rms_after_px:.3f} px "
        f"k {one.model.params[:2].round(4)}, iterated {it.rms_after_px:.4f} px {it.model.identifiable()}"
    )
    assert 2.2 < one.rms_before_px < 2.7  # spec [S]: 2.49 (A) / 2.38 (B)
    assert one.rms_before_px / one.rms_after_px > TOL["one_pass_gain"]
    assert one.model.params[0] < truth[0] - 0.005  # one pass is biased low (spec: 0.071)
    truth_combos = _combos(BookDistortion(truth, CENTRE, RHO))
    assert np.abs(_combos(it.model) - truth_combos).max() < TOL["iterated_params"]
    assert it.rms_after_px < 0.1


def test_gauge_only_combinations_are_identified():
    """Straight lines fix p1 + s1 and p2 + s2; moving along (p, s) ~ (-1, +1) barely bends lines."""
    base = BookDistortion(CASE_B, CENTRE, RHO)
    shifted = BookDistortion(CASE_B + np.array([0, 0, -0.002, 0, 0.002, 0]), CENTRE, RHO)
    a, b = _protocol(base.params), _protocol(shifted.params)
    ra = straightness([o.all_points() for o in a])[0]
    rb = straightness([o.all_points() for o in b])[0]
    assert abs(ra - rb) < 0.02 * ra  # the same straightness: a (near) projective warp
    assert np.allclose(_combos(base)[2:], _combos(shifted)[2:])


def test_noisy_protocol_meets_band():
    sigma = 0.3
    rng = np.random.default_rng(3)
    res = fit_line_distortion(_protocol(CASE_A, sigma, rng), CENTRE, RHO, terms="radial", iterations=5)
    assert res.rms_after_px <= 1.5 * sigma + 0.3
    assert abs(res.model.params[0] - 0.08) < 0.01


def test_as_printed_variant_round_trip():
    truth = CASE_B
    obs = _protocol(truth, dv_variant="as_printed")
    good = fit_line_distortion(obs, CENTRE, RHO, iterations=5, dv_variant="as_printed")
    assert np.abs(_combos(good.model) - _combos(BookDistortion(truth, CENTRE, RHO))).max() < 1e-3
    assert good.rms_after_px < 0.1


def test_too_few_lines_raise():
    obs = _protocol(CASE_A)[:2]
    with pytest.raises(DegenerateInputError, match="2 usable straight lines") as err:
        fit_line_distortion(obs, CENTRE, RHO)
    assert "periphery" in err.value.advice
    with pytest.raises(DegenerateInputError, match="at least 5"):
        lines_from_points([np.zeros((3, 2))], CENTRE)


def test_look_up_table_inverts_the_model():
    m = BookDistortion(CASE_B * 0.5, (40.0, 30.0), 40.0)
    mx, my = undistortion_maps(m, (80, 60))
    src = np.c_[mx.ravel(), my.ravel()].astype(float)
    uu, vv = np.meshgrid(np.arange(80.0), np.arange(60.0))
    assert np.abs(m.correct(src) - np.c_[uu.ravel(), vv.ravel()]).max() < 1e-3  # float32 tables


@pytest.fixture(scope="module")
def extended_edge_frame():
    """One rendered view of the A4 extended-edge dodecagon (R = 80 mm) nearly facing the default
    camera (1280 x 960, f = 1100 px) with OpenCV k1 = -0.2, lines reaching the image border."""
    from labtool.patterns.dodecagon import dodecagon_layout
    from labtool.sim.datasets import default_camera
    from labtool.sim.render import RenderSettings, render_exposures
    from labtool.sim.views import target_scene

    cam = default_camera(k1=-0.2)
    layout = dodecagon_layout(80.0, extended_edges=True)
    z = np.array([0.0, 0.0, 1.0])
    R = (
        g.rotation_about(np.array([1.0, 0.3, 0.0]), np.deg2rad(6))
        @ np.diag([1.0, -1, -1])
        @ g.rotation_about(z, np.pi / 2)
    )
    scene = target_scene(layout, R, np.array([3.0, -2.0, 225.0]))
    frame = render_exposures(
        scene, cam, np.eye(3), np.zeros(3), [RenderSettings()], np.random.default_rng(0)
    )[0]
    return frame


def test_rendered_extended_edges_k1(extended_edge_frame):
    f = extended_edge_frame
    cam = f.truth.camera
    det = detect_extended_edges(f.image)
    assert det.ok and len(det.lines) == 12
    # detected points are accurate: with the true lens they are straight to a few hundredths px
    assert straightness([cam.undistort_pixels(ln.all_points()) for ln in det.lines])[0] < 0.1
    cv = fit_opencv_lines(det.lines, cam.K, cam.image_size, terms="radial")
    book = fit_line_distortion(det.lines, tuple(cam.K[:2, 2]), cam.image_size[0] / 2, iterations=5)
    conv, mismatch = book_to_opencv(book.model, cam.K, cam.image_size, "radial")
    print(
        f"straightness before {cv.rms_before_px:.3f} px; OpenCV model after {cv.rms_after_px:.4f} px, "
        f"k1 {cv.dist[0]:.5f} k2 {cv.dist[1]:.5f}; book model after {book.rms_after_px:.3f} px "
        f"{book.model.identifiable()}, as OpenCV k1 {conv[0]:.4f} (mismatch {mismatch:.2f} px)"
    )
    assert cv.rms_before_px / cv.rms_after_px >= TOL["render_gain"]
    assert abs(cv.dist[0] / -0.2 - 1) < TOL["render_k1_rel"]
    # the book's cubic-only model cannot invert k1 = -0.2 to 10x near the corners, but helps 5x+
    assert book.rms_before_px / book.rms_after_px > 5.0
    assert 0.0 < book.model.params[0] < 0.2
