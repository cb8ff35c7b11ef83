"""The display pose from rendered frames of the simulated lab (the issue's second acceptance).

1280x960 camera (f about 1100 px, k1 = -0.1), a 1280x1024 display (p = 0.264 mm) about 0.5 m
away and out of view, a hard-disk platter (radii 47.498/12.5 mm) on a board with two printed
orthogonal lines, five mirror poses with pose angles 22-54 degrees; the camera and display stay
fixed (the paper's Table 2). Frames: black, white and the 42 Gray-code frames, supersampled
4x4, blur 0.7 px, noise 2 grey levels (the simulated lab's defaults).

The Gray-code frames are synthesised from one ray-cast map of which display pixel each camera
sub-sample sees (:func:`labtool.sim.mirror_scene.synthesize_mirror_frames`); that is exact for an
emissive display through a planar mirror, and :func:`test_synthesised_frames_match_the_ray_caster`
checks it against frames ray cast in full.
"""

from __future__ import annotations

import numpy as np
import pytest

from labtool.geometry import angle_between_rotations, rvec_from_R, sampson_distance
from labtool.mirror import check_mirror_placement, solve_display_pose, solve_from_features
from labtool.mirror.plane import circle_image_conic
from labtool.models.camera import CameraModel
from labtool.sim.mirror import square_segments
from labtool.sim.mirror_rig import lab_rig, reference_rig, synthetic_features
from labtool.sim.mirror_scene import build_mirror_scene, display_pixel_map, synthesize_mirror_frames
from labtool.sim.render import RenderSettings, render
from labtool.structured import graycode

POSES = [(22.0, -30.0), (30.0, 25.0), (38.0, -15.0), (46.0, 30.0), (54.0, 0.0)]  # (pose angle, x mm)


@pytest.fixture(scope="module")
def results():
    out = []
    for k, (angle, x) in enumerate(POSES):
        rig = lab_rig(angle, x_mm=x)
        frames = synthesize_mirror_frames(rig, RenderSettings(), np.random.default_rng(10 + k)).frames
        res = solve_display_pose(rig.camera, frames, rig.radii, rig.display_size, rig.pitch_mm)
        out.append((rig, res))
    return out


def test_display_pose_from_rendered_frames(results):
    print(
        "\nmirror normal              pose   rvec (rad)                     T (mm)                     "
        "rot err   T err   RMS px  corr"
    )
    for rig, res in results:
        rot = np.degrees(angle_between_rotations(res.R, rig.R_display))
        dT = np.linalg.norm(res.T - rig.T_display)
        n, r, T = res.plane.n, res.rvec, res.T
        print(
            f"({n[0]:+.4f},{n[1]:+.4f},{n[2]:+.4f})  {res.plane.pose_angle_deg:4.1f}  "
            f"({r[0]:+.4f},{r[1]:+.4f},{r[2]:+.4f})  ({T[0]:+8.3f},{T[1]:+8.3f},{T[2]:+8.3f})  "
            f"{rot:.4f}   {dT:.3f}   {res.rms_px:.3f}  {res.n_correspondences}"
        )
        assert abs(res.plane.pose_angle_deg - rig.pose_angle_deg) < 0.1
        assert rot < 0.3
        assert dT < 1.0
    r_true = rvec_from_R(results[0][0].R_display)
    T_true = results[0][0].T_display.round(3)
    print(f"truth: rvec ({r_true[0]:+.4f},{r_true[1]:+.4f},{r_true[2]:+.4f})  T {T_true}")


def test_spread_across_mirror_poses(results):
    """The paper's Table 2 statistics: mean, sample std and range of r and T over the poses,
    and the largest pairwise rotation difference."""
    rv = np.array([res.rvec for _, res in results])
    T = np.array([res.T for _, res in results])
    pair = max(
        np.degrees(angle_between_rotations(a.R, b.R))
        for i, (_, a) in enumerate(results)
        for _, b in results[i + 1 :]
    )
    print(
        f"\nrvec mean {rv.mean(0).round(5)} std {rv.std(0, ddof=1).round(5)} range {np.ptp(rv, 0).round(5)}"
    )
    print(f"T    mean {T.mean(0).round(3)} mm std {T.std(0, ddof=1).round(3)} range {np.ptp(T, 0).round(3)}")
    print(f"largest pairwise rotation difference {pair:.4f} deg (Table 2 of the paper: 1.78 deg)")
    assert pair < 0.3
    assert np.all(np.ptp(T, 0) < 1.0)


def test_result_reports_the_diagnostics(results):
    _, res = results[2]
    d = res.to_dict()
    for key in (
        "R",
        "T",
        "rvec",
        "mirror_normal",
        "mirror_distance_mm",
        "pose_angle_deg",
        "rms_px",
        "n_correspondences",
        "std",
        "candidates",
        "lowest_bits",
        "n_decoded_pixels",
    ):
        assert key in d
    assert d["n_decoded_pixels"] > 10000 and d["n_correspondences"] >= 1000
    assert min(c["kappa"] for c in d["candidates"]) < 0.005 < 0.05 < max(c["kappa"] for c in d["candidates"])
    assert 0 < d["rms_px"] < 1.0
    assert np.all(np.asarray(d["std"]["T_mm"]) < 1.0) and d["std"]["normal_deg"] < 0.05


def test_synthesised_frames_match_the_ray_caster():
    """Frames synthesised from the sub-sample map equal frames ray cast in full (up to the
    sub-sample jitter), for the white frame and a Gray-code frame (small camera, no noise)."""
    cam = CameraModel(np.array([[550.0, 0, 319.5], [0, 550.0, 239.5], [0, 0, 1]]), np.zeros(5), (640, 480))
    rig = lab_rig(38.0, camera=cam)
    st = RenderSettings(noise_grey=0.0)
    P = graycode.patterns(*rig.display_size)
    pick = [1, 14]  # white, a column bit with 64-pixel stripes
    syn = synthesize_mirror_frames(
        rig, st, np.random.default_rng(0), display_images=[P[i] for i in pick]
    ).frames
    scene = build_mirror_scene(rig)
    disp = scene.find("display")
    for img, k in zip(syn, pick, strict=True):
        disp.show(P[k])
        traced = render(scene, cam, np.eye(3), np.zeros(3), st, np.random.default_rng(0)).image
        diff = np.abs(img.astype(int) - traced.astype(int))
        lit = traced > 60
        assert lit.sum() > 2000
        assert diff.mean() < 0.2 and np.percentile(diff[lit], 99) <= 12, (diff.mean(), diff.max())


SMALL = CameraModel(np.array([[550.0, 0, 319.5], [0, 550.0, 239.5], [0, 0, 1]]), np.zeros(5), (640, 480))


@pytest.mark.parametrize("angle", [0.0, 20.0, 40.0])
def test_square_with_diagonals_is_found_and_paired(angle):
    """The recommended target (spec §4): a square with its diagonals; the lines are paired
    automatically and the right mirror plane is chosen."""
    rig = lab_rig(38.0, camera=SMALL)
    rig.line_segments = square_segments(170.0, angle)
    scene = build_mirror_scene(rig)
    black = render(scene, SMALL, np.eye(3), np.zeros(3), RenderSettings(), np.random.default_rng(0)).image
    chk = check_mirror_placement(black, SMALL, rig.radii)
    assert chk.ok, chk.reason
    assert len(chk.lines) >= 4
    assert np.degrees(np.arccos(chk.plane.n @ rig.n)) < 0.05
    assert min(chk.plane.kappas) < 0.005 and max(chk.plane.kappas) > 0.1


def test_gray_code_through_the_mirror_pixel_centres():
    """DM-7 (spec §9.2): pixel-centre sampling (no integration), I = 40 + 0.7 P + N(0, 2^2),
    tau = 20; every annulus pixel decodes exactly, and with exact rims and lines the pose is
    exact to 0.01 % (spec reference for pose 1: 20 271 pixels, RMS 0.070 px, e_r 0.0006 %,
    e_T 0.0024 %)."""
    rig = reference_rig(0)
    cam = rig.camera
    W, H = rig.display_size
    w, h = cam.image_size
    vv, uu = np.mgrid[0:h, 0:w]
    idx, _ = display_pixel_map(build_mirror_scene(rig), cam, np.c_[uu.ravel(), vv.ravel()].astype(float))
    idx = idx.reshape(h, w)
    rng = np.random.default_rng(0)
    frames = []
    for p in graycode.patterns(W, H):
        img = 40.0 + np.where(idx >= 0, 0.7 * p.reshape(-1)[np.maximum(idx, 0)], 0.0)
        frames.append(np.clip(np.rint(img + rng.normal(0, 2.0, img.shape)), 0, 255).astype(np.uint8))
    # the annulus with a margin (spec: 2 px from both rims), from the exact rim conics
    E1 = circle_image_conic(cam.K, rig.n, rig.C, rig.radii[0])
    E2 = circle_image_conic(cam.K, rig.n, rig.C, rig.radii[1])
    pix = np.c_[uu.ravel(), vv.ravel()].astype(float)
    mask = ((sampson_distance(E1, pix) < -2) & (sampson_distance(E2, pix) > 2)).reshape(h, w) & (idx >= 0)
    dec = graycode.decode(frames, W, H, mask=mask, threshold=20.0)
    assert dec.columns.lowest_bit == 0 and dec.rows.lowest_bit == 0
    assert dec.valid.sum() == mask.sum() > 15000
    true_m, true_n = idx % W, idx // W
    assert np.array_equal(dec.columns.block[mask], true_m[mask])
    assert np.array_equal(dec.rows.block[mask], true_n[mask])
    corr = graycode.correspondences(dec, max_groups=10**6)
    f = synthetic_features(rig, rng)
    res = solve_from_features(
        cam, f.outer_px, f.inner_px, f.line_px, corr.display_px, corr.image_px, rig.radii, rig.pitch_mm
    )
    e_r = (
        100
        * np.linalg.norm(res.rvec - rvec_from_R(rig.R_display))
        / np.linalg.norm(rvec_from_R(rig.R_display))
    )
    e_T = 100 * np.linalg.norm(res.T - rig.T_display) / np.linalg.norm(rig.T_display)
    print(
        f"\nDM-7: {dec.n_valid} pixels decoded exactly, {len(corr)} correspondences, "
        f"RMS {res.rms_px:.3f} px, e_r {e_r:.4f} %, e_T {e_T:.4f} %"
    )
    assert e_r <= 0.01 and e_T <= 0.01
    assert res.rms_px < 0.15
