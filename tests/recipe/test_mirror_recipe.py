"""The annular-mirror recipe headless on the simulated mirror lab, against its ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from labtool.cli import app
from labtool.geometry import angle_between_rotations

ROOT = Path(__file__).resolve().parents[2]
TOL = {"rotation_deg": 0.3, "translation_mm": 1.0}  # the annular-mirror issue's rendered-image bounds


def test_annular_mirror_recipe_recovers_the_display_pose(tmp_path):
    from devices.profiles import load_profile

    cam = load_profile("sim-mirror").sim.camera  # a camera model as a dodecagon session would give
    model = {
        "image_size": [cam.width, cam.height],
        "K": [[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]],
        "dist": list(cam.dist),
    }
    (tmp_path / "camera.json").write_text(json.dumps(model))
    (tmp_path / "answers.toml").write_text(f'[camera]\ncamera = "{tmp_path / "camera.json"}"\n')
    r = CliRunner().invoke(
        app,
        [
            "run",
            str(ROOT / "recipes" / "annular-mirror-display.toml"),
            "--headless",
            "--devices",
            "sim-mirror",
            "--answers",
            str(tmp_path / "answers.toml"),
            "--session-dir",
            str(tmp_path / "s"),
            "--name",
            "m",
            "-q",
        ],
        catch_exceptions=False,
    )
    assert r.exit_code == 0, r.stderr
    root = tmp_path / "s" / "m"
    s = json.loads((root / "session.json").read_text())
    assert [s["steps"][k]["state"] for k in ("camera", "mirror", "scan", "solve", "save")] == ["done"] * 5
    scan = [f for f in s["frames"] if f["step"] == "scan"]
    assert len(scan) == 44 and all((root / "frames" / f["file"]).is_file() for f in scan)
    truth = scan[0]["meta"]["truth"]
    pose = json.loads((root / "results" / "display_pose.json").read_text())
    rot = np.degrees(angle_between_rotations(np.array(pose["R"]), np.array(truth["R"])))
    dt = np.linalg.norm(np.array(pose["T"]) - np.array(truth["T"]))
    print(f"display pose error: {rot:.4f} deg, {dt:.3f} mm; pose angle {pose['pose_angle_deg']:.1f} deg")
    assert rot < TOL["rotation_deg"] and dt < TOL["translation_mm"]
    assert abs(s["steps"]["mirror"]["pose_angle_deg"] - truth["pose_angle_deg"]) < 1.0
    assert (root / "recording.rrd").is_file()
