"""The ``sim-mirror`` profile: the sim camera sees the sim projector's display through an annular
mirror (issue 7). End to end: the devices capture a Gray-code scan that
:func:`labtool.mirror.annular.solve_display_pose` turns back into the true display pose.

Error definitions: rotation error = the angle of ``R_est R_true^T`` (degrees); translation
error = ``|T_est - T_true|`` (mm), ``X_cam = R X_display + T``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from devices.factory import build_devices
from devices.profiles import load_profile
from devices.sim_mirror_lab import MirrorFrameTruth, MirrorLab
from devices.sweep import capture_pattern
from labtool.errors import InputError
from labtool.geometry import angle_between_rotations
from labtool.mirror.annular import check_mirror_placement, solve_display_pose
from labtool.sim import camera_rays
from labtool.sim.mirror_rig import lab_display_pose, lab_rig
from labtool.structured import graycode


@pytest.fixture(scope="module")
def scan():
    """The full frame set (black, white, Gray-code bits) captured through the devices, and the lab."""
    devs = build_devices("sim-mirror")
    with devs:
        W, H = devs.projector.resolution
        frames = [capture_pattern(devs.camera, devs.projector, img) for img in graycode.patterns(W, H)]
    return devs, frames


def test_profile_declares_the_mirror_scene():
    prof = load_profile("sim-mirror")
    sc = prof.sim.scene
    assert sc.kind == "annular-mirror" and prof.rig is None
    assert (sc.mirror.outer_radius_mm, sc.mirror.inner_radius_mm) == (47.498, 12.5)
    assert (sc.display.width, sc.display.height, sc.display.pitch_mm) == (1280, 1024, 0.264)
    assert (prof.projector.width, prof.projector.height) == (1280, 1024)
    cam = prof.sim.camera
    assert (cam.width, cam.height, cam.fx, cam.dist[0]) == (1280, 960, 1100.0, -0.1)
    # the existing profiles keep their scene
    assert load_profile("sim").sim.scene.kind == load_profile("sim-small").sim.scene.kind == "target"


def test_lab_geometry_is_mirror_rigs_lab():
    """The profile's scene is :func:`labtool.sim.mirror_rig.lab_rig` at 35 degrees."""
    lab = build_devices("sim-mirror").lab
    assert isinstance(lab, MirrorLab)
    ref = lab_rig(35.0, camera=lab.camera)
    R, T = lab_display_pose()
    np.testing.assert_allclose(lab.rig.R_display, R, atol=1e-12)
    np.testing.assert_allclose(lab.rig.T_display, T, atol=1e-9)
    np.testing.assert_allclose(lab.rig.C, ref.C, atol=1e-6)
    np.testing.assert_allclose(lab.rig.n, ref.n, atol=1e-9)
    assert lab.rig.pose_angle_deg == pytest.approx(35.0, abs=1e-6)
    assert lab.projector.resolution == (1280, 1024)


PROFILE = """
name = "mirror-test"
[camera]
backend = "sim"
[projector]
backend = "sim"
width = {w}
height = 1024
[sim.scene]
kind = "{kind}"
[sim.scene.mirror]
{mirror}
"""


@pytest.mark.parametrize(
    ("w", "kind", "mirror", "message"),
    [
        (800, "annular-mirror", "pose_angle_deg = 35.0", "projector width x height must be 1280x1024"),
        (1280, "target", "pose_angle_deg = 35.0", "mirror only apply to kind = 'annular-mirror'"),
        (1280, "annular-mirror", "reflectivity = 0.8", "needs mirror.pose_angle_deg or mirror.centre_mm"),
        (
            1280,
            "annular-mirror",
            "pose_angle_deg = 30.0\ncentre_mm = [0.0, 0.0, 400.0]",
            "either pose_angle_deg or centre_mm",
        ),
        (1280, "annular-mirror", "pose_angle_deg = 35.0\ninner_radius_mm = 50.0", "must be below"),
    ],
)
def test_bad_scene_is_an_input_error(tmp_path, w, kind, mirror, message):
    path = tmp_path / "p.toml"
    path.write_text(PROFILE.format(w=w, kind=kind, mirror=mirror))
    with pytest.raises(InputError, match=r"p\.toml") as err:
        load_profile(path)
    assert message in str(err.value)


def test_unreachable_pose_angle_and_explicit_placement(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(PROFILE.format(w=1280, kind="annular-mirror", mirror="pose_angle_deg = 80.0"))
    with pytest.raises(InputError, match=r"sim\.scene\.mirror: the mirror path reaches pose angles"):
        build_devices(path)
    # centre and normal given explicitly (normal of either sign; oriented away from the camera)
    placed = "centre_mm = [0.0, -41.0, 405.0]\nnormal = [0.0, -0.6, -0.8]"
    path.write_text(PROFILE.format(w=1280, kind="annular-mirror", mirror=placed))
    lab = build_devices(path).lab
    np.testing.assert_allclose(lab.rig.n, [0.0, 0.6, 0.8])
    assert lab.rig.d == pytest.approx(0.6 * -41.0 + 0.8 * 405.0)


def _annulus_radius(truth: MirrorFrameTruth) -> np.ndarray:
    """Per camera pixel (H, W): distance (mm) from the rim centre of the point where its ray
    meets the mirror plane (through the distortion)."""
    cam, rig = truth.camera, truth.rig
    w, h = cam.image_size
    vv, uu = np.mgrid[0:h, 0:w]
    d = camera_rays(cam, np.c_[uu.ravel(), vv.ravel()].astype(float))
    X = d * (rig.d / (d @ rig.n))[:, None]
    return np.linalg.norm(X - rig.C, axis=1).reshape(h, w)


def test_white_minus_black_shows_only_in_the_annulus(scan):
    _, frames = scan
    black, white = frames[0], frames[1]
    diff = white.image.astype(int) - black.image.astype(int)
    r = _annulus_radius(black.metadata["truth"])
    outer, inner = black.metadata["truth"].rig.radii
    inside = (r > inner + 2.0) & (r < outer - 2.0)  # 2 mm (>= 4 px) clear of the blurred rims
    outside = (r < inner - 2.0) | (r > outer + 2.0)
    out = np.abs(diff[outside])
    print(
        f"\nwhite - black: inside the annulus median {np.median(diff[inside]):.0f} "
        f"(min {diff[inside].min()}), outside |diff| mean {out.mean():.2f} max {out.max()}"
    )
    assert inside.sum() > 30000
    assert np.all(diff[inside] > 150)  # 0.9 * 255 through the mirror, minus noise
    assert out.mean() < 3.0 and out.max() <= 20  # noise only
    lit = diff > 60
    assert lit[outside].sum() == 0 and lit.sum() >= inside.sum()


def test_frames_carry_the_projector_counter_and_the_truth(scan):
    devs, frames = scan
    assert [f.metadata["projector_frame"] for f in frames] == list(range(1, len(frames) + 1))
    truth = frames[5].metadata["truth"]
    assert isinstance(truth, MirrorFrameTruth)
    rig = devs.lab.rig
    d = json.loads(json.dumps(truth.to_dict()))  # plain lists and floats
    np.testing.assert_allclose(d["R"], rig.R_display)
    np.testing.assert_allclose(d["T"], rig.T_display)
    np.testing.assert_allclose(d["mirror_normal"], rig.n)
    assert d["mirror_distance_mm"] == pytest.approx(rig.n @ rig.C)
    assert d["pose_angle_deg"] == pytest.approx(35.0, abs=1e-6)
    np.testing.assert_allclose(d["K"], devs.lab.camera.K)
    np.testing.assert_allclose(d["dist"], devs.lab.camera.dist)
    assert d["radii_mm"] == [47.498, 12.5] and d["display_size"] == [1280, 1024] and d["pitch_mm"] == 0.264
    assert d["kind"] == "annular-mirror" and d["render"]["noise_grey"] == 2.0
    R, T = truth.poses["display"]
    np.testing.assert_allclose(R, rig.R_display)
    np.testing.assert_allclose(T, rig.T_display)
    assert truth.features["mirror/outer_rim"].shape[1] == 2 and "board/line_1" in truth.features


def test_noise_is_seeded_per_frame(scan):
    """Frame k's noise depends only on (camera seed, k): re-rendering reproduces it exactly."""
    devs, frames = scan
    lab = devs.lab
    state = lab.snapshot()  # the last pattern is still shown
    k = len(frames) - 1
    again = lab.render(state, rng=np.random.default_rng([devs.camera.seed, k])).image
    assert np.array_equal(again, frames[k].image)
    other = lab.render(state, rng=np.random.default_rng([devs.camera.seed, k + 1])).image
    assert 0 < np.abs(other.astype(int) - again.astype(int)).mean() < 3.0


def test_placement_check_on_the_black_frame(scan):
    _, frames = scan
    truth = frames[0].metadata["truth"]
    chk = check_mirror_placement(frames[0].image, truth.camera, truth.rig.radii)
    assert chk.ok, chk.reason
    angle = truth.rig.pose_angle_deg
    print(f"\nplacement check: pose angle {chk.pose_angle_deg:.3f} deg (truth {angle:.3f})")
    assert abs(chk.pose_angle_deg - angle) < 1.0
    assert len(chk.lines) >= 2


def test_gray_code_scan_gives_the_display_pose(scan):
    _, frames = scan
    truth = frames[0].metadata["truth"]
    prof = load_profile("sim-mirror")
    m, d = prof.sim.scene.mirror, prof.sim.scene.display
    res = solve_display_pose(
        truth.camera,
        [f.image for f in frames],
        (m.outer_radius_mm, m.inner_radius_mm),
        (d.width, d.height),
        d.pitch_mm,
    )
    rot = float(np.degrees(angle_between_rotations(res.R, truth.rig.R_display)))
    dT = float(np.linalg.norm(res.T - truth.rig.T_display))
    n_err = float(np.degrees(np.arccos(min(1.0, res.plane.n @ truth.rig.n))))
    print(
        f"\ndisplay pose through the devices: rotation error {rot:.4f} deg, translation error {dT:.3f} mm, "
        f"mirror normal error {n_err:.4f} deg, RMS {res.rms_px:.3f} px, "
        f"{res.n_correspondences} correspondences"
    )
    assert rot < 0.3 and dT < 1.0


def test_scaled_lab_sees_the_display():
    """``sim_scale`` gives a smaller camera with the same view (and its own display map)."""
    devs = build_devices("sim-mirror", sim_scale=0.25)
    with devs:
        assert devs.camera.resolution == (320, 240)
        W, H = devs.projector.resolution
        black = capture_pattern(devs.camera, devs.projector, np.zeros((H, W), np.uint8))
        white = capture_pattern(devs.camera, devs.projector, np.full((H, W), 255, np.uint8))
    lit = (white.image.astype(int) - black.image.astype(int)) > 60
    assert 1500 < lit.sum() < 3000  # about 1/16 of the full camera's 37 000 annulus pixels
