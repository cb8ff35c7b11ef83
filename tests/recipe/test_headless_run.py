"""The dodecagon recipe run headless on the simulated lab: session store, recording, resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from labtool.cli import app

ROOT = Path(__file__).resolve().parents[2]
RECIPE = ROOT / "recipes" / "dodecagon-intrinsics.toml"
TOL = {"focal_rel": 1e-3, "pp_px": 0.5, "k1": 0.01}  # the dodecagon issue's tolerances


def _entities(rrd: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for chunk in RrdReader(str(rrd)).stream().to_chunks():
        out.setdefault(str(chunk.entity_path), []).append(chunk)
    return out


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("sessions")
    r = CliRunner().invoke(
        app,
        ["run", str(RECIPE), "--headless", "--session-dir", str(d), "--name", "run", "--json", "-q"],
        catch_exceptions=False,
    )
    assert r.exit_code == 0, r.stderr
    return d / "run", json.loads(r.stdout[r.stdout.index("{") :])


def test_headless_run_calibrates_to_ground_truth(sim_run):
    root, out = sim_run
    assert out["status"] == "success"
    s = json.loads((root / "session.json").read_text())
    assert s["status"] == "done"
    assert [s["steps"][k]["state"] for k in ("print", "capture", "solve", "save")] == ["done"] * 4
    truth = s["frames"][0]["meta"]["truth"]
    K, Kt = np.array(out["calibration"]["K"]), np.array(truth["K"])
    print("sim run K error:", K[0, 0] / Kt[0, 0] - 1, K[1, 1] / Kt[1, 1] - 1, K[:2, 2] - Kt[:2, 2])
    assert abs(K[0, 0] / Kt[0, 0] - 1) < TOL["focal_rel"] and abs(K[1, 1] / Kt[1, 1] - 1) < TOL["focal_rel"]
    assert np.hypot(*(K[:2, 2] - Kt[:2, 2])) < TOL["pp_px"]
    assert abs(out["calibration"]["dist"][0] - truth["dist"][0]) < TOL["k1"]
    # every frame is on disk, named in order, with its features and the rig position it was taken at
    assert [f["file"] for f in s["frames"]] == [f"capture_{i:04d}.png" for i in range(12)]
    for f in s["frames"]:
        assert (root / "frames" / f["file"]).is_file()
        assert (root / "features" / f["file"].replace(".png", ".json")).is_file()
        assert set(f["rig"]) == {"X", "Y"}
    assert (root / "results" / "camera.yaml").read_text().startswith("%YAML:1.0")
    import cv2

    fs = cv2.FileStorage(str(root / "results" / "camera.yaml"), cv2.FILE_STORAGE_READ)
    assert np.allclose(fs.getNode("camera_matrix").mat(), K)


def test_recording_holds_frames_features_poses_and_result(sim_run):
    root, out = sim_run
    ents = _entities(root / "recording.rrd")
    assert "/world/cam/image" in ents
    frames = [v for c in ents["/world/cam/image"] for v in c.to_record_batch().column("frame").to_pylist()]
    assert sorted(set(frames)) == list(range(12))
    assert "/world/cam/image/features/vertices" in ents
    views = [p for p in ents if p.startswith("/world/views/")]
    assert len({p.split("/")[3] for p in views}) == 12  # one frustum per view
    assert "/results/camera" in ents and "/results/rms/per_iteration" in ents
    # the K in the recording is the solved one (rerun's pixel centres are at +0.5)
    pins = [
        c for p in views for c in ents[p] if "Pinhole:image_from_camera" in c.to_record_batch().schema.names
    ]
    M = np.array(pins[0].to_record_batch().column("Pinhole:image_from_camera").to_pylist()[0]).reshape(3, 3).T
    K = np.array(out["calibration"]["K"])
    assert np.allclose(M[:2, :2], K[:2, :2]) and np.allclose(M[:2, 2], K[:2, 2] + 0.5)


def test_resolve_is_bit_identical(sim_run):
    root, _ = sim_run
    before = (root / "results" / "calibration.json").read_bytes()
    r = CliRunner().invoke(app, ["resolve", str(root), "--json"], catch_exceptions=False)
    assert r.exit_code == 0, r.stderr
    assert json.loads(r.stdout)["identical"] is True
    assert (root / "results" / "calibration.json").read_bytes() == before


def _run(args, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "labtool.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        **kw,
    )


def test_killed_run_resumes_without_losing_or_duplicating_frames(tmp_path):
    common = [
        "--headless",
        "--devices",
        "sim-small",
        "--session-dir",
        str(tmp_path),
        "--seed",
        "7",
        "-q",
        "--no-record",
    ]
    ref = _run(["run", str(RECIPE), *common, "--name", "reference"])
    victim = _run(["run", str(RECIPE), *common, "--name", "killed"])
    frames = tmp_path / "killed" / "frames"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and len(list(frames.glob("*.png"))) < 4:
        assert victim.poll() is None, victim.communicate()
        time.sleep(0.05)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    n_killed = len(list(frames.glob("capture_*.png")))
    assert 4 <= n_killed < 12
    state = json.loads((tmp_path / "killed" / "session.json").read_text())
    assert state["steps"]["capture"]["state"] == "running"
    resumed = _run(["run", "--resume", str(tmp_path / "killed"), "--headless", "-q", "--no-record"])
    assert resumed.wait(timeout=600) == 0, resumed.communicate()
    assert ref.wait(timeout=600) == 0, ref.communicate()
    s = json.loads((tmp_path / "killed" / "session.json").read_text())
    names = [f["file"] for f in s["frames"]]
    assert names == [f"capture_{i:04d}.png" for i in range(12)]  # none lost, none twice
    assert sorted(p.name for p in frames.glob("*.png")) == names
    a = json.loads((tmp_path / "killed" / "results" / "calibration.json").read_text())
    b = json.loads((tmp_path / "reference" / "results" / "calibration.json").read_text())
    assert a["K"] == b["K"] and a["dist"] == b["dist"] and a["rms_px"] == b["rms_px"]


def test_review_sample_session_without_display(monkeypatch, tmp_path):
    import shutil

    src = ROOT / "sample_sessions" / "dodecagon-sim"
    dst = tmp_path / "dodecagon-sim"
    shutil.copytree(src, dst)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    r = CliRunner().invoke(app, ["review", str(dst)], catch_exceptions=False)
    assert r.exit_code == 0, r.stderr
    assert "12 images" in r.stdout and "--serve-web" in r.stdout
    r = CliRunner().invoke(app, ["resolve", str(dst), "--json"], catch_exceptions=False)
    # bit-identity is not promised across machines (BLAS kernels differ); agreement is
    out = json.loads(r.stdout)
    assert r.exit_code == 0 and out["agrees"] is True, out["change_std"]
