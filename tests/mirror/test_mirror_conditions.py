"""The display-mirror acceptance of issue 10 under camera responses: "rotation within 0.3 degrees
and translation within 1 mm on 5 poses, linear and sRGB response", boards with thin printed lines.

Five mirror poses of the simulated lab (pose angles 22-54 degrees) on the 640x480 camera of
``test_thin_lines`` (f 550 px), boards printed with a 150 mm square and its diagonals or a '+' of
two crossing strokes, 1.5-3 mm wide, under a light gradient. Each pose's Gray-code frame set is
rendered once and encoded linearly and with sRGB (the same linear image, each its own noise;
:func:`labtool.sim.mirror_scene.synthesize_mirror_frame_sets`); the solver is not told which.
``bench/mirror_conditions.py`` runs the same at 1280x960 and with gamma 2.2.
"""

from __future__ import annotations

import numpy as np
import pytest

from labtool.geometry import angle_between_rotations, sampson_distance
from labtool.mirror import solve_display_pose
from labtool.mirror.plane import fit_rim_conic
from labtool.mirror.response import estimate_response_from_frames, linearise
from labtool.mirror.rims import detect_rims
from labtool.models.camera import CameraModel
from labtool.sim.imaging.sensor import light_gradient, srgb_oetf
from labtool.sim.mirror import plus_segments, square_segments
from labtool.sim.mirror_rig import MirrorRig, lab_rig
from labtool.sim.mirror_scene import build_mirror_scene, synthesize_mirror_frame_sets
from labtool.sim.render import RenderSettings

SMALL = CameraModel(np.array([[550.0, 0, 319.5], [0, 550.0, 239.5], [0, 0, 1]]), np.zeros(5), (640, 480))
POSES = [(22.0, -30.0), (30.0, 25.0), (38.0, -15.0), (46.0, 30.0), (54.0, 0.0)]  # (pose angle, x mm)
BOARDS = [
    ("square", 15.0, 1.5),
    ("plus", 60.0, 2.0),
    ("square", 35.0, 3.0),
    ("plus", 20.0, 1.5),
    ("square", 55.0, 2.0),
]
RESPONSES = {"linear": None, "srgb": srgb_oetf}


def _rig(k: int) -> tuple[MirrorRig, float]:
    angle, x = POSES[k]
    kind, board_angle, width = BOARDS[k]
    rig = lab_rig(angle, x_mm=x, camera=SMALL)
    rig.line_segments = (
        square_segments(150.0, board_angle, gap_mm=0.0) if kind == "square" else plus_segments(board_angle)
    )
    return rig, width


@pytest.fixture(scope="module")
def solved() -> dict[tuple[int, str], tuple[MirrorRig, list[np.ndarray], object]]:
    """(pose, response) -> (rig, frames, result), every pose rendered once for both responses."""
    out = {}
    shading = light_gradient(SMALL.image_size, 0.3, 20.0)
    for k in range(len(POSES)):
        rig, width = _rig(k)
        scene = build_mirror_scene(rig)
        scene.find("board").line_width_mm = width
        sets = synthesize_mirror_frame_sets(
            rig,
            RenderSettings(),
            np.random.default_rng(20 + k),
            list(RESPONSES.values()),
            scene=scene,
            shading=shading,
        )
        for name, fs in zip(RESPONSES, sets, strict=True):
            res = solve_display_pose(SMALL, fs.frames, rig.radii, rig.display_size, rig.pitch_mm)
            out[(k, name)] = (rig, fs.frames, res)
    return out


@pytest.mark.parametrize("response", list(RESPONSES))
@pytest.mark.parametrize("k", range(len(POSES)))
def test_display_pose_within_the_bound(solved, k, response):
    rig, _, res = solved[(k, response)]
    rot = float(np.degrees(angle_between_rotations(res.R, rig.R_display)))
    dT = float(np.linalg.norm(res.T - rig.T_display))
    print(
        f"\npose {POSES[k][0]:g} deg {BOARDS[k]} {response}: rot {rot:.4f} deg, T {dT:.3f} mm, "
        f"gamma {res.extra['response_gamma']:.3f}, std T {np.linalg.norm(res.std['T_mm']):.3f} mm"
    )
    assert rot < 0.3
    assert dT < 1.0


def test_response_exponent_is_estimated_from_the_frames(solved):
    """Near 1 for the linear camera; sRGB's effective exponent (2.2-2.4) for the sRGB camera."""
    for k in range(len(POSES)):
        lin = solved[(k, "linear")][2].extra["response_gamma"]
        srgb = solved[(k, "srgb")][2].extra["response_gamma"]
        assert abs(lin - 1.0) < 0.05, (k, lin)
        assert 2.1 < srgb < 2.45, (k, srgb)


def _rim_bias(rig: MirrorRig, rims) -> tuple[float, float]:
    """Mean signed distance (px, positive outwards) of the detected rim points to the true rims."""
    out = []
    for r, rim in zip(rig.radii, (rims.outer, rims.inner), strict=True):
        th = np.linspace(0, 2 * np.pi, 360, endpoint=False)
        X = rig.plane_point(r * np.c_[np.cos(th), np.sin(th)]) @ SMALL.K.T
        out.append(float(np.mean(sampson_distance(fit_rim_conic(X[:, :2] / X[:, 2:]), rim.points))))
    return out[0], out[1]


def test_rims_in_linear_light_are_unbiased_under_srgb(solved):
    """Located in the sRGB grey levels the rims move about 0.6 px towards the black mirror; in
    the image linearised with the estimated exponent they sit on the true rims."""
    rig, frames, res = solved[(2, "srgb")]
    raw = _rim_bias(rig, detect_rims(frames[0], SMALL))
    fixed = _rim_bias(rig, detect_rims(frames[0], SMALL, response_gamma=res.extra["response_gamma"]))
    print(
        f"\nrim bias outer/inner px: as encoded {raw[0]:+.3f}/{raw[1]:+.3f}, "
        f"linearised {fixed[0]:+.3f}/{fixed[1]:+.3f}"
    )
    assert raw[0] < -0.3 and raw[1] > 0.3
    assert abs(fixed[0]) < 0.08 and abs(fixed[1]) < 0.08


def _complement_frames(
    gamma: float, rng: np.random.Generator, dtype=np.uint8, top: float = 255.0
) -> list[np.ndarray]:
    """Black, white and 6 pattern/inverse pairs of a 60x80 display patch whose stripe coverage
    varies smoothly (partly lit pixels everywhere), encoded with ``x ** (1 / gamma)``."""
    h, w = 60, 80
    z = np.full((h, w), 0.01)
    wh = 0.85 * np.ones((h, w))
    u = np.linspace(0, 1, w)[None, :] + np.linspace(0, 0.3, h)[:, None]
    lin = [z, wh]
    for j in range(6):
        c = 0.5 + 0.5 * np.sin(2 * np.pi * (j + 1) * u)
        lin += [z + c * (wh - z), z + (1 - c) * (wh - z)]

    def enc(x: np.ndarray) -> np.ndarray:
        e = top * x ** (1 / gamma) + rng.normal(0, 1.0 * top / 255, x.shape)
        return np.clip(np.rint(e), 0, top).astype(dtype)

    return [enc(x) for x in lin]


@pytest.mark.parametrize("gamma", [1.0, 1.8, 2.2, 2.6])
def test_complement_identity_gives_the_exponent(gamma):
    rng = np.random.default_rng(3)
    est = estimate_response_from_frames(_complement_frames(gamma, rng))
    assert not est.reason and est.n_pixels > 1000
    assert abs(est.gamma - gamma) < 0.03 * gamma, est
    # the same on 12-bit data in uint16 and on float frames in [0, 1]
    twelve = estimate_response_from_frames(_complement_frames(gamma, rng, np.uint16, 4095.0))
    floats = [f.astype(np.float32) / 255 for f in _complement_frames(gamma, rng)]
    assert abs(twelve.gamma - gamma) < 0.03 * gamma
    assert abs(estimate_response_from_frames(floats).gamma - gamma) < 0.03 * gamma


def test_response_not_estimated_says_why():
    black = np.zeros((40, 40), np.uint8)
    assert estimate_response_from_frames([black, black]).reason == "no pattern pairs in the frame set"
    est = estimate_response_from_frames([black] * 6)
    assert est.gamma == 1.0 and "does not show" in est.reason
    white = np.full((40, 40), 200, np.uint8)
    est = estimate_response_from_frames([black, white, white, black, black, white])  # no stripe edges
    assert est.gamma == 1.0 and "stripe edges" in est.reason


def test_linearise():
    g = np.array([[0.0, 127.5, 255.0, -3.0]])
    assert np.allclose(linearise(g, 2.0), [[0.0, 63.75, 255.0, 0.0]])
    assert linearise(g, 1.0) is g
