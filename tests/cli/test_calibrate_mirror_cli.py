"""``labtool calibrate display-mirror`` end to end on rendered frames, and its exit codes."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from labtool.cli.calibrate_mirror import register
from labtool.geometry import angle_between_rotations
from labtool.models.camera import CameraModel
from labtool.sim.mirror_rig import lab_rig
from labtool.sim.mirror_scene import render_mirror_frames
from labtool.sim.render import RenderSettings

runner = CliRunner()
CAM = CameraModel(
    np.array([[550.0, 0, 319.5], [0, 550.0, 239.5], [0, 0, 1]]), [-0.05, 0, 0, 0, 0], (640, 480)
)


def _app() -> typer.Typer:
    app = typer.Typer()
    calibrate = typer.Typer()

    @calibrate.callback()
    def _calibrate() -> None:
        """Calibrate."""

    register(calibrate)
    app.add_typer(calibrate, name="calibrate")
    return app


APP = _app()


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    out = tmp_path_factory.mktemp("scan")
    rig = lab_rig(35.0, camera=CAM)
    render_mirror_frames(out, rig, RenderSettings(), seed=5)
    return out, rig


def _args(folder, *extra, camera=None, radii="47.498,12.5", display="1280x1024"):
    return [
        "calibrate",
        "display-mirror",
        "--camera",
        str(camera or folder / "camera.json"),
        "--frames",
        str(folder),
        "--radii",
        radii,
        "--display",
        display,
        "--pitch",
        "0.264",
        *extra,
    ]


def test_frame_set_on_disk(scan):
    folder, _ = scan
    names = sorted(p.name for p in folder.glob("frame_*.png"))
    assert names[0] == "frame_000.png" and names[-1] == "frame_043.png" and len(names) == 44
    truth = json.loads((folder / "truth.json").read_text())
    assert {"R", "T", "mirror_normal", "mirror_distance_mm", "pose_angle_deg", "camera"} <= set(truth)
    assert json.loads((folder / "camera.json").read_text()).keys() >= {"image_size", "K", "dist"}


def test_calibrates_and_writes_json(scan, tmp_path):
    folder, _ = scan
    out = tmp_path / "display.json"
    r = runner.invoke(APP, _args(folder, "--json", str(out)))
    assert r.exit_code == 0, r.output + r.stderr
    assert "display pose" in r.output and "pose angle" in r.output
    data = json.loads(out.read_text())
    for key in (
        "R",
        "T",
        "rvec",
        "mirror_normal",
        "mirror_distance_mm",
        "pose_angle_deg",
        "rms_px",
        "n_correspondences",
    ):
        assert key in data
    truth = json.loads((folder / "truth.json").read_text())
    R, T = np.array(data["R"]), np.array(data["T"])
    assert np.degrees(angle_between_rotations(R, np.array(truth["R"]))) < 0.3
    assert np.linalg.norm(T - np.array(truth["T"])) < 1.0
    assert abs(data["pose_angle_deg"] - truth["pose_angle_deg"]) < 0.2
    assert np.allclose(data["rvec"], truth["rvec"], atol=0.01)
    assert data["n_correspondences"] > 500 and data["rms_px"] < 1.0
    assert data["generated_by"]["labtool"]


@pytest.mark.parametrize(
    "change, message",
    [
        ({"radii": "47.5"}, "--radii"),
        ({"radii": "12.5,47.5"}, "OUTER > INNER"),
        ({"display": "1280by1024"}, "--display"),
        ({"display": "300x200"}, "more than the 36 frames"),
        ({"camera": "missing.json"}, "no such camera model"),
    ],
)
def test_bad_input_exits_2(scan, tmp_path, change, message):
    folder, _ = scan
    kw = dict(change)
    if "camera" in kw:
        kw["camera"] = tmp_path / kw["camera"]
    r = runner.invoke(APP, _args(folder, **kw))
    assert r.exit_code == 2, r.output + r.stderr
    assert message in r.stderr and r.stderr.startswith("labtool: error:") and r.stderr.count("\n") == 1


def test_incomplete_folder_and_bad_camera_exit_2(scan, tmp_path):
    folder, _ = scan
    part = tmp_path / "part"
    part.mkdir()
    for i in range(10):
        shutil.copy(folder / f"frame_{i:03d}.png", part)
    r = runner.invoke(APP, _args(part, camera=folder / "camera.json"))
    assert r.exit_code == 2 and "34 of the 44 frames are missing (first: frame_010.png)" in r.stderr
    bad = tmp_path / "cam.json"
    bad.write_text('{"K": [[1, 0, 0]]}')
    r = runner.invoke(APP, _args(folder, camera=bad))
    assert r.exit_code == 2 and "camera model" in r.stderr
    small = tmp_path / "small.json"
    small.write_text(json.dumps(CameraModel(CAM.K, CAM.dist, (320, 240)).to_dict()))
    r = runner.invoke(APP, _args(folder, camera=small))
    assert r.exit_code == 2 and "640x480 px but the camera model is 320x240" in r.stderr


def test_calibration_failure_exits_3(tmp_path):
    rig = lab_rig(35.0, camera=CAM)
    rig.T_display = rig.T_display + np.array([900.0, 0.0, 0.0])  # the display is not seen in the mirror
    render_mirror_frames(tmp_path, rig, RenderSettings(), seed=6)
    r = runner.invoke(APP, _args(tmp_path))
    assert r.exit_code == 3, r.output + r.stderr
    assert "the display does not show in the mirror" in r.stderr and r.stderr.count("\n") == 1
