"""Thin printed lines beside the annular mirror (1.5-3 mm strokes): squares with their
diagonals (all strokes joined at the corners), crosses and L shapes at several in-plane angles,
a shading gradient, linear and sRGB responses, 8-bit and 12-bit input.

Truth: the board's segment end points projected through the pinhole part of the camera (the
fitted lines are in undistorted px). The error of a detected line is the RMS distance of the
true line over the detected extent.
"""

from __future__ import annotations

import numpy as np
import pytest

from labtool.geometry import angle_between_rotations
from labtool.mirror import LinesNotFound, solve_display_pose
from labtool.mirror.lines import detect_lines
from labtool.mirror.rims import detect_rims
from labtool.models.camera import CameraModel
from labtool.sim.mirror import cross_segments, square_segments
from labtool.sim.mirror_rig import MirrorRig, lab_rig
from labtool.sim.mirror_scene import build_mirror_scene, synthesize_mirror_frames
from labtool.sim.render import RenderSettings

SMALL = CameraModel(np.array([[550.0, 0, 319.5], [0, 550.0, 239.5], [0, 0, 1]]), np.zeros(5), (640, 480))
BLACK = [np.zeros((1024, 1280), np.uint8)]


def srgb(L: np.ndarray) -> np.ndarray:
    L = np.clip(L, 0.0, 1.0)
    return np.where(L <= 0.0031308, 12.92 * L, 1.055 * L ** (1 / 2.4) - 0.055)


def shading(camera: CameraModel) -> np.ndarray:
    w, h = camera.image_size
    return (0.55 + 0.45 * np.linspace(0, 1, w))[None, :] * (1.0 - 0.15 * np.linspace(0, 1, h))[:, None]


def ell_segments(angle_deg: float) -> np.ndarray:
    a = np.radians(angle_deg)
    u1, u2 = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    c = -65.0 * (u1 + u2)
    return np.array([[c, c + 130.0 * u1], [c, c + 130.0 * u2]])


def crossing_segments(angle_deg: float) -> np.ndarray:
    """Two strokes crossing each other (a '+') beside the mirror."""
    a = np.radians(angle_deg)
    u1, u2 = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    c = 75.0 * u1 + 70.0 * u2
    return np.array([[c - 70 * u1, c + 70 * u1], [c - 70 * u2, c + 70 * u2]])


def black_frame(rig: MirrorRig, width_mm: float, response, seed: int = 0) -> np.ndarray:
    scene = build_mirror_scene(rig)
    scene.find("board").line_width_mm = width_mm
    return synthesize_mirror_frames(
        rig,
        RenderSettings(),
        np.random.default_rng(seed),
        display_images=BLACK,
        scene=scene,
        shading=shading(rig.camera),
        response=response,
    ).frames[0]


def true_lines(rig: MirrorRig) -> list[np.ndarray]:
    out = []
    for a, b in np.asarray(rig.line_segments, float):
        X = rig.plane_point(np.array([a, b]), rig.board_offset_mm) @ rig.camera.K.T
        x = X[:, :2] / X[:, 2:]
        d = x[1] - x[0]
        n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        out.append(np.r_[n, -n @ x[0]])
    return out


def line_errors(lines, truth) -> list[float]:
    """RMS distance (px) of the matching true line over each detected line's extent."""
    errs = []
    for ln in lines:
        m = ln.undistorted.mean(0)
        cand = [
            t
            for t in truth
            if abs(ln.line[0] * t[1] - ln.line[1] * t[0]) < 0.02 and abs(m @ t[:2] + t[2]) < 3
        ]
        assert cand, "a detected line matches no printed line"
        t = min(cand, key=lambda t: abs(m @ t[:2] + t[2]))
        u = np.array([-ln.line[1], ln.line[0]])
        s = (ln.undistorted - m) @ u
        foot = m - (m @ ln.line[:2] + ln.line[2]) * ln.line[:2]
        F = foot + np.linspace(s.min(), s.max(), 50)[:, None] * u
        errs.append(float(np.sqrt(np.mean((F @ t[:2] + t[2]) ** 2))))
    return errs


def distinct_truth(rig: MirrorRig) -> int:
    """Number of distinct image lines among the printed segments (the diagonal pieces either side
    of the mirror are one line)."""
    T = true_lines(rig)
    keep: list[np.ndarray] = []
    for t in T:
        if not any(abs(t[0] * k[1] - t[1] * k[0]) < 1e-3 and abs(abs(t[2]) - abs(k[2])) < 1.0 for k in keep):
            keep.append(t)
    return len(keep)


LAYOUTS = {
    "square": lambda a: square_segments(150.0, a, gap_mm=0.0),
    "cross": cross_segments,
    "crossing": crossing_segments,
    "ell": ell_segments,
}


@pytest.mark.parametrize("response", [None, srgb], ids=["linear", "srgb"])
@pytest.mark.parametrize("width_mm", [1.5, 3.0])
@pytest.mark.parametrize(
    ("layout", "angle"),
    [("square", 0.0), ("square", 35.0), ("cross", 20.0), ("crossing", 60.0), ("ell", 10.0)],
)
def test_thin_lines_match_the_projected_lines(layout, angle, width_mm, response):
    rig = lab_rig(38.0, camera=SMALL)
    rig.line_segments = LAYOUTS[layout](angle)
    img = black_frame(rig, width_mm, response)
    rims = detect_rims(img, SMALL)
    lines = detect_lines(img, rims, SMALL)
    err = line_errors(lines, true_lines(rig))
    print(f"\n{layout} {angle} deg {width_mm} mm: {len(lines)} lines, error px {np.round(err, 3)}")
    assert len(lines) == distinct_truth(rig)
    assert max(err) < 0.1


def test_12_bit_and_float_input_give_the_same_lines():
    rig = lab_rig(38.0, camera=SMALL)
    rig.line_segments = square_segments(150.0, 25.0, gap_mm=0.0)
    img = black_frame(rig, 1.5, srgb).astype(float) / 255.0
    rims = detect_rims(img, SMALL)
    ref = detect_lines(img, rims, SMALL)
    for x in (np.rint(img * 4095).astype(np.uint16), img.astype(np.float32)):
        got = detect_lines(x, detect_rims(x, SMALL), SMALL)
        assert len(got) == len(ref) == 6
        assert max(line_errors(got, true_lines(rig))) < 0.1


def test_rejection_says_what_was_found():
    """One printed line only: the reason counts it and names the shorter strokes, if any."""
    rig = lab_rig(38.0, camera=SMALL)
    rig.line_segments = cross_segments(20.0)[:1]
    img = black_frame(rig, 1.5, None)
    rims = detect_rims(img, SMALL)
    with pytest.raises(LinesNotFound, match=r"found 1 printed line\(s\) of at least 100 px"):
        detect_lines(img, rims, SMALL)
    rig.line_segments = np.zeros((0, 2, 2))
    img = black_frame(rig, 1.5, None)
    with pytest.raises(LinesNotFound, match=r"no thin dark stroke|none has a straight stroke"):
        detect_lines(img, detect_rims(img, SMALL), SMALL)


POSES = [(22.0, -30.0), (30.0, 25.0), (38.0, -15.0), (46.0, 30.0), (54.0, 0.0)]


@pytest.mark.parametrize("k", range(5))
def test_display_pose_with_a_thin_square_and_diagonals(k):
    """End to end, linear response with shading: 1.5 mm square with its diagonals."""
    angle, x = POSES[k]
    rig = lab_rig(angle, x_mm=x, camera=SMALL)
    rig.line_segments = square_segments(150.0, 15.0 + 20 * k, gap_mm=0.0)
    scene = build_mirror_scene(rig)
    scene.find("board").line_width_mm = 1.5
    frames = synthesize_mirror_frames(
        rig, RenderSettings(), np.random.default_rng(10 + k), scene=scene, shading=shading(SMALL)
    ).frames
    res = solve_display_pose(SMALL, frames, rig.radii, rig.display_size, rig.pitch_mm)
    rot = np.degrees(angle_between_rotations(res.R, rig.R_display))
    dT = np.linalg.norm(res.T - rig.T_display)
    print(f"\npose {angle} deg: rot {rot:.4f} deg, T {dT:.3f} mm, {len(res.extra['lines_px'])} lines")
    assert rot < 0.3 and dT < 1.0
