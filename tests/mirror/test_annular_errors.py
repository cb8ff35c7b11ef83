"""Every bad input of the display-mirror calibration raises its typed error with advice.

Image-level cases render a small (640x480) simulated lab; the others use exact features.
"""

from __future__ import annotations

import numpy as np
import pytest

from labtool.errors import CalibrationError, InputError
from labtool.mirror import (
    AmbiguityUnresolved,
    BadLines,
    DisplayNotVisible,
    InsufficientCorrespondences,
    LinesNotFound,
    LinesNotOrthogonal,
    MirrorNotFound,
    NotAnEllipse,
    PoseAngleTooLarge,
    RefinementFailed,
    RimMismatch,
    RimOccluded,
    SolveOptions,
    check_mirror_placement,
    estimate_mirror_plane,
    solve_display_pose,
    solve_from_features,
)
from labtool.mirror.plane import circle_pose_candidates, fit_rim_conic, orthogonality
from labtool.models.camera import CameraModel
from labtool.sim.mirror import cross_segments
from labtool.sim.mirror_rig import lab_rig, reference_rig, synthetic_features
from labtool.sim.mirror_scene import build_mirror_scene, synthesize_mirror_frames
from labtool.sim.render import RenderSettings, render
from labtool.sim.scene import FlatPolygon
from labtool.structured import graycode

CAM = CameraModel(np.array([[550.0, 0, 319.5], [0, 550.0, 239.5], [0, 0, 1]]), np.zeros(5), (640, 480))


def _black(rig, **scene_kw) -> np.ndarray:
    scene = build_mirror_scene(rig, **scene_kw)
    return render(scene, rig.camera, np.eye(3), np.zeros(3), RenderSettings(), np.random.default_rng(0)).image


def _assert_typed(exc_info, cls) -> None:
    err = exc_info.value
    assert isinstance(err, cls) and isinstance(err, CalibrationError) and err.exit_code == 3
    assert err.advice, f"{cls.__name__} without advice"


@pytest.fixture(scope="module")
def good_frames():
    rig = lab_rig(38.0, camera=CAM)
    return rig, synthesize_mirror_frames(rig, RenderSettings(), np.random.default_rng(1)).frames


def test_good_placement_passes_the_live_check(good_frames):
    rig, frames = good_frames
    chk = check_mirror_placement(frames[0], rig.camera, rig.radii)
    assert chk.ok and chk.reason == "" and len(chk.lines) == 2
    assert chk.pose_angle_deg == pytest.approx(38.0, abs=0.2)
    assert len(chk.rims.outer.points) > 200 and len(chk.rims.inner.points) > 50


def test_no_mirror_found():
    rig = lab_rig(38.0, camera=CAM)
    scene = build_mirror_scene(rig)
    scene.objects = [o for o in scene.objects if o.name != "mirror"]
    black = render(scene, CAM, np.eye(3), np.zeros(3), RenderSettings(), np.random.default_rng(0)).image
    with pytest.raises(MirrorNotFound) as ei:
        solve_display_pose(CAM, [black] * 44, rig.radii, rig.display_size, rig.pitch_mm)
    _assert_typed(ei, MirrorNotFound)
    chk = check_mirror_placement(black, CAM, rig.radii)
    assert not chk.ok and "no annular mirror" in chk.reason


def test_rim_cut_by_the_image_border():
    rig = lab_rig(38.0, camera=CAM)
    K = CAM.K.copy()
    K[0, 2] -= 255.0  # the mirror now extends beyond the left border
    rig.camera = CameraModel(K, np.zeros(5), CAM.image_size)
    with pytest.raises(RimOccluded) as ei:
        check_mirror_placement(_black(rig), rig.camera, rig.radii).ok or None
        solve_display_pose(rig.camera, [_black(rig)] * 44, rig.radii, rig.display_size, rig.pitch_mm)
    _assert_typed(ei, RimOccluded)


@pytest.mark.parametrize("reflectance", [0.5, 0.03])
def test_rim_occluded(reflectance):
    """A bright or a dark object (a finger, a cable) across the outer rim."""
    rig = lab_rig(38.0, camera=CAM)
    R = rig.R_world_plane  # columns e1, -e2, -n: the bar lies radially along e2, across the rim
    centre = rig.C - 20.0 * rig.n - 47.0 * R[:, 1]
    finger = FlatPolygon(
        "finger",
        R,
        centre,
        vertices=np.array([[-5, -25], [5, -25], [5, 25], [-5, 25.0]]),
        reflectance=reflectance,
    )
    black = _black(rig, extra=[finger])
    with pytest.raises(RimOccluded) as ei:
        solve_display_pose(CAM, [black] * 44, rig.radii, rig.display_size, rig.pitch_mm)
    _assert_typed(ei, RimOccluded)
    assert "occluded" in str(ei.value)


def test_lines_missing():
    rig = lab_rig(38.0, camera=CAM)
    rig.line_segments = np.zeros((0, 2, 2))
    with pytest.raises(LinesNotFound) as ei:
        solve_display_pose(CAM, [_black(rig)] * 44, rig.radii, rig.display_size, rig.pitch_mm)
    _assert_typed(ei, LinesNotFound)


def test_lines_not_orthogonal():
    rig = lab_rig(38.0, camera=CAM)
    a, b = cross_segments(25.0)
    R60 = np.array(
        [[np.cos(np.radians(30)), -np.sin(np.radians(30))], [np.sin(np.radians(30)), np.cos(np.radians(30))]]
    )
    rig.line_segments = np.array([a, (b - b.mean(0)) @ R60.T + b.mean(0)])  # 60 degrees apart
    black = _black(rig)
    with pytest.raises(LinesNotOrthogonal) as ei:
        solve_display_pose(CAM, [black] * 44, rig.radii, rig.display_size, rig.pitch_mm)
    _assert_typed(ei, LinesNotOrthogonal)
    chk = check_mirror_placement(black, CAM, rig.radii)
    assert not chk.ok and "not orthogonal" in chk.reason and chk.rims is not None


def test_ambiguity_unresolved_at_the_blind_orientation():
    """The line orientation where the false candidate also sees orthogonal lines (spec §6)."""
    rig = reference_rig(0)
    K = rig.camera.K

    def kappa_false(angle: float) -> float:
        rig.line_segments = cross_segments(angle)
        f = synthetic_features(rig, np.random.default_rng(0))
        cands = circle_pose_candidates(fit_rim_conic(f.outer_px), K, 50.0)
        L = np.array([np.r_[np.polyfit(p[:, 0], p[:, 1], 1)[::-1]] for p in f.line_px])
        L = np.c_[L[:, 1], -np.ones(2), L[:, 0]]  # y = a x + c  ->  a x - y + c = 0
        return max(orthogonality(K, L, c.n) for c in cands)

    angles = np.arange(0.0, 180.0, 0.5)
    blind = angles[int(np.argmin([kappa_false(a) for a in angles]))]
    rig.line_segments = cross_segments(blind)
    f = synthetic_features(rig, np.random.default_rng(0))
    with pytest.raises(AmbiguityUnresolved) as ei:
        estimate_mirror_plane(rig.camera, f.outer_px, f.inner_px, f.line_px, rig.radii)
    _assert_typed(ei, AmbiguityUnresolved)
    assert "rotate the line pair" in ei.value.advice


def test_pose_angle_over_60_degrees():
    rig = reference_rig(0)
    rig.n = np.array([0.0, -np.sin(np.radians(65)), np.cos(np.radians(65))])
    f = synthetic_features(rig, np.random.default_rng(0))
    with pytest.raises(PoseAngleTooLarge) as ei:
        estimate_mirror_plane(
            rig.camera, f.outer_px, f.inner_px, f.line_px, rig.radii, SolveOptions(tau_sep=0.0)
        )
    _assert_typed(ei, PoseAngleTooLarge)
    assert "65.0 deg" in str(ei.value)
    # the live check refuses it with the same reason, on a rendered frame
    steep = lab_rig(38.0, camera=CAM)
    steep.n = np.array([0.0, np.sin(np.radians(64)), np.cos(np.radians(64))])
    steep.line_segments = cross_segments(25.0, (95.0, 90.0), 70.0)  # long enough when foreshortened
    chk = check_mirror_placement(_black(steep), CAM, steep.radii, SolveOptions(tau_sep=0.0))
    assert (
        not chk.ok and "pose angle is 64" in chk.reason and chk.pose_angle_deg == pytest.approx(64, abs=0.3)
    )


def test_too_few_decoded_pixels(good_frames):
    rig, frames = good_frames
    flat = list(frames[:2]) + [frames[k - (k % 2)] for k in range(2, len(frames))]  # inverse = pattern
    with pytest.raises(InsufficientCorrespondences) as ei:
        solve_display_pose(CAM, flat, rig.radii, rig.display_size, rig.pitch_mm)
    _assert_typed(ei, InsufficientCorrespondences)
    assert "decoded" in str(ei.value)


def test_display_not_visible_in_the_mirror():
    rig = lab_rig(38.0, camera=CAM)
    rig.T_display = rig.T_display + np.array([900.0, 0.0, 0.0])  # the display moved far aside
    frames = synthesize_mirror_frames(rig, RenderSettings(), np.random.default_rng(2)).frames
    with pytest.raises(DisplayNotVisible) as ei:
        solve_display_pose(CAM, frames, rig.radii, rig.display_size, rig.pitch_mm)
    _assert_typed(ei, DisplayNotVisible)


def test_bad_frame_sets_are_input_errors(good_frames):
    rig, frames = good_frames
    with pytest.raises(InputError, match="needs 44 frames"):
        solve_display_pose(CAM, frames[:-2], rig.radii, rig.display_size, rig.pitch_mm)
    small = [f[:240, :320] for f in frames]
    with pytest.raises(InputError, match="320x240 px but the camera model is 640x480"):
        solve_display_pose(CAM, small, rig.radii, rig.display_size, rig.pitch_mm)
    with pytest.raises(InputError, match="needs 36 frames"):
        solve_display_pose(CAM, frames, rig.radii, (300, 200), rig.pitch_mm)
    assert graycode.frame_count(300, 200) == 36


def test_feature_level_degeneracies():
    rig = reference_rig(0)
    f = synthetic_features(rig, np.random.default_rng(0))
    cam = rig.camera
    with pytest.raises(NotAnEllipse):
        estimate_mirror_plane(cam, np.c_[np.arange(50.0), np.arange(50.0)], f.inner_px, f.line_px, rig.radii)
    with pytest.raises(RimMismatch):
        estimate_mirror_plane(cam, f.outer_px, f.inner_px + np.array([60.0, 0.0]), f.line_px, rig.radii)
    with pytest.raises(RimMismatch):
        estimate_mirror_plane(cam, f.inner_px, f.outer_px, f.line_px, rig.radii)
    par = [f.line_px[0], f.line_px[0] + np.array([0.0, 40.0])]
    with pytest.raises(BadLines):
        estimate_mirror_plane(cam, f.outer_px, f.inner_px, par, rig.radii)
    with pytest.raises(RefinementFailed) as ei:
        estimate_mirror_plane(cam, f.outer_px, f.inner_px, f.line_px, (50.0, 32.0))  # wrong inner radius
    _assert_typed(ei, RefinementFailed)
    plane = estimate_mirror_plane(cam, f.outer_px, f.inner_px, f.line_px, rig.radii)
    with pytest.raises(InsufficientCorrespondences, match="only 30"):
        solve_from_features(
            cam, None, None, None, f.display_px[:30], f.image_px[:30], rig.radii, 0.264, plane=plane
        )
    row = f.display_px[:, 1] == f.display_px[0, 1]
    with pytest.raises(InsufficientCorrespondences, match="collinear"):
        solve_from_features(
            cam,
            None,
            None,
            None,
            f.display_px[row][:60].repeat(1, 0),
            f.image_px[row][:60],
            rig.radii,
            0.264,
            SolveOptions(min_correspondences=10),
            plane=plane,
        )
