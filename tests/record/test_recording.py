"""``labtool.record`` and ``labtool review`` / ``labtool record``: the .rrd written from a session
store, read back with ``rerun.chunk.RrdReader``.

The session is synthetic (no renderer): three 160x120 frames of a drawn dodecagon seen by a known
pinhole camera, their features, a calibration.json and residuals.json in the store's formats.
Frame 2 has no features (rejected), so it has no pose and no residuals.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import rerun as rr
import typer
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from labtool.cli import review as review_cli
from labtool.cli.review import register
from labtool.errors import RecordingError
from labtool.geometry.rotations import R_from_rvec, rvec_from_R
from labtool.patterns.dodecagon import regular_polygon_vertices
from labtool.record import (
    RECORDING_FILE,
    RESIDUAL_SCALE,
    format_summary,
    rerun_pinhole_matrix,
    summarize_recording,
    write_recording,
)
from labtool.session import Session

W, H = 160, 120
K = np.array([[200.0, 0.0, 79.5], [0.0, 200.0, 59.5], [0.0, 0.0, 1.0]])
DIST = [0.01, -0.002, 0.0, 0.0, 0.0]
RADIUS_MM = 40.0
RMS_HISTORY = [0.5, 0.12, 0.05]
WARNING = "view 3 cut by the image border"


def _pose(i: int) -> tuple[np.ndarray, np.ndarray]:
    """Pattern-to-camera pose of view ``i``: ``x_cam = R @ X + t`` (mm); tilted ~20 deg, 400 mm away."""
    rvec = np.array([np.pi + 0.35 * (i - 1), 0.3 * (i % 2), 0.1 * i])
    return R_from_rvec(rvec), np.array([3.0 * i, -2.0, 400.0 + 10 * i])


def _project(R: np.ndarray, t: np.ndarray, XY: np.ndarray) -> np.ndarray:
    X = np.c_[XY, np.zeros(len(XY))] @ R.T + t
    uv = X[:, :2] / X[:, 2:]
    return uv @ K[:2, :2].T + K[:2, 2]


def _build_session(parent: Path, *, with_results: bool = True) -> Path:
    """A small session store; returns its folder."""
    s = Session.create(
        parent,
        Path("recipes/synthetic.toml"),
        "[recipe]\nname = 'synthetic'\n",
        "synthetic",
        profile="sim",
        seed=7,
        command="labtool run synthetic.toml --headless",
        name="synth",
    )
    s.set_step("print", "done", circumradius_mm=RADIUS_MM)
    V = regular_polygon_vertices(RADIUS_MM, 12)
    views, poses, residuals = [], [], []
    for i in range(3):
        R, t = _pose(i)
        uv = _project(R, t, V)
        img = np.full((H, W), 200, np.uint8)
        cv2.fillPoly(img, [np.round(uv * 16).astype(np.int32)], 30, lineType=cv2.LINE_AA, shift=4)
        rec = s.add_frame(
            "capture",
            i,
            img,
            rig={"X": float(i)},
            meta={"truth": {"K": K, "dist": DIST, "R_cam_target": R, "t_cam_target": t}},
        )
        if i == 2:
            s.write_features(
                rec,
                {"ok": False, "reason": "pattern cut by the image border", "vertices": [], "edge_points": []},
            )
            views.append(
                {"file": rec.file, "used": False, "reason": "no features", "rms_px": None, "tilt_deg": None}
            )
            poses.append(None)
            residuals.append(None)
            continue
        edges = [
            _project(R, t, V[k] + np.linspace(0.2, 0.8, 4)[:, None] * (V[(k + 1) % 12] - V[k]))
            for k in range(12)
        ]
        s.write_features(rec, {"ok": True, "reason": "", "vertices": uv, "edge_points": edges})
        views.append(
            {"file": rec.file, "used": True, "reason": "", "rms_px": 0.04 + 0.01 * i, "tilt_deg": 20.0}
        )
        poses.append({"rvec": rvec_from_R(R), "t_mm": t})
        ep = np.vstack(edges)
        residuals.append(
            {
                "file": rec.file,
                "vertex_residuals": 0.01 * np.c_[np.arange(12), -np.arange(12)],
                "edge_points": ep,
                "edge_residuals": np.full(len(ep), 0.02 if i == 0 else -0.02),
            }
        )
    if with_results:
        s.write_result(
            "calibration.json",
            {
                "method": "dodecagon",
                "image_size": [W, H],
                "K": K,
                "dist": DIST,
                "rms_px": RMS_HISTORY[-1],
                "std": {"fx": 0.3, "fy": 0.3, "cx": 0.2, "cy": 0.2, "k1": 0.001},
                "K_linear": K,
                "views": views,
                "poses": poses,
                "rms_history": RMS_HISTORY,
            },
        )
        s.write_result("residuals.json", {"views": residuals})
        s.set_step("solve", "done", rms_px=RMS_HISTORY[-1], used_views=2)
    s.warn(WARNING)
    s.set_status("done")
    return s.root


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _build_session(tmp_path_factory.mktemp("sessions"))


@pytest.fixture(scope="module")
def rrd(session_dir: Path) -> Path:
    return write_recording(session_dir)


def _chunks(path: Path) -> dict[str, list[tuple[bool, Any]]]:
    """entity path (no leading '/') -> [(is_static, record batch)] of the recording store."""
    out: dict[str, list[tuple[bool, Any]]] = {}
    for c in RrdReader(str(path)).stream().to_chunks():
        out.setdefault(c.entity_path.lstrip("/"), []).append((c.is_static, c.to_record_batch()))
    return out


def _rows(chunks: dict, entity: str, column: str, timeline: str | None = "frame") -> list[tuple[Any, Any]]:
    """(timeline value or None if static, value) of ``column`` at ``entity``, sorted by time."""
    rows = []
    for _, rb in chunks.get(entity, []):
        if column not in rb.schema.names:
            continue
        has_time = timeline is not None and timeline in rb.schema.names
        times = rb.column(timeline).to_pylist() if has_time else [None] * rb.num_rows
        rows += list(zip(times, rb.column(column).to_pylist(), strict=True))
    return sorted(rows, key=lambda r: -1 if r[0] is None else r[0])


def _mat(col_major: list[float]) -> np.ndarray:
    """A rerun Mat3x3 as read back (column-major) -> (3, 3)."""
    return np.asarray(col_major, float).reshape(3, 3).T


def test_frames_on_the_frame_timeline(rrd: Path, session_dir: Path) -> None:
    assert rrd == session_dir / RECORDING_FILE and rrd.is_file()
    ch = _chunks(rrd)
    rows = _rows(ch, "world/cam/image", "EncodedImage:blob")
    assert [f for f, _ in rows] == [0, 1, 2]
    for f, blob in rows:  # the PNG bytes as stored, not re-encoded
        assert bytes(blob[0]) == (session_dir / "frames" / f"capture_{f:04d}.png").read_bytes()
    assert [m for _, m in _rows(ch, "world/cam/image", "EncodedImage:media_type")] == [["image/png"]] * 3


def test_features_and_residual_arrows(rrd: Path, session_dir: Path) -> None:
    ch = _chunks(rrd)
    feats = json.loads((session_dir / "features" / "capture_0000.json").read_text())
    verts = _rows(ch, "world/cam/image/features/vertices", "Points2D:positions")
    assert [f for f, _ in verts] == [0, 1, 2]
    # rerun puts pixel centres at +0.5: positions are shifted at the logging edge
    np.testing.assert_allclose(np.array(verts[0][1]), np.array(feats["vertices"]) + 0.5, atol=1e-4)
    assert verts[2][1] == []  # frame 2 was rejected: no stale vertices from frame 1
    edges = _rows(ch, "world/cam/image/features/edge_points", "Points2D:positions")
    assert [len(p) for _, p in edges] == [48, 48, 0]

    res = json.loads((session_dir / "results" / "residuals.json").read_text())["views"]
    arrows = _rows(ch, "world/cam/image/residuals_x100/vertices", "Arrows2D:vectors")
    np.testing.assert_allclose(
        np.array(arrows[1][1]), RESIDUAL_SCALE * np.array(res[1]["vertex_residuals"]), atol=1e-5
    )
    assert arrows[2][1] == []
    e_vec = _rows(ch, "world/cam/image/residuals_x100/edges", "Arrows2D:vectors")
    e_org = _rows(ch, "world/cam/image/residuals_x100/edges", "Arrows2D:origins")
    vec, org = np.array(e_vec[0][1]), np.array(e_org[0][1])
    np.testing.assert_allclose(org, np.array(res[0]["edge_points"]) + 0.5, atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(vec, axis=1), RESIDUAL_SCALE * 0.02, rtol=1e-4)
    # each arrow is normal to its side (4 points per side, sides in vertex order) ...
    V = np.array(feats["vertices"])
    tangents = np.repeat(np.roll(V, -1, axis=0) - V, 4, axis=0)
    norms = np.linalg.norm(vec, axis=1) * np.linalg.norm(tangents, axis=1)
    cos = np.einsum("ij,ij->i", vec, tangents) / norms
    assert np.abs(cos).max() < 1e-3
    # ... and points from the observed point to the model side: residual = (p - model) . n with
    # n = (-t_y, t_x), so a positive residual gives an arrow along -n
    n = np.c_[-tangents[:, 1], tangents[:, 0]]
    assert (np.einsum("ij,ij->i", vec, n) < 0).all()


def test_poses_one_frustum_per_used_view(rrd: Path) -> None:
    ch = _chunks(rrd)
    views = sorted(e for e in ch if e.startswith("world/views/"))
    assert views == ["world/views/capture_0000", "world/views/capture_0001"]
    for i, ent in enumerate(views):
        R, t = _pose(i)
        [(_, m)] = _rows(ch, ent, "Transform3D:mat3x3", None)
        [(_, tr)] = _rows(ch, ent, "Transform3D:translation", None)
        [(_, rel)] = _rows(ch, ent, "Transform3D:relation", None)
        np.testing.assert_allclose(_mat(m[0]), R, atol=1e-6)
        np.testing.assert_allclose(tr[0], t, atol=1e-4)
        assert rel == [rr.TransformRelation.ChildFromParent.value]  # x_cam = R X + t: camera from pattern
        [(_, pin)] = _rows(ch, ent, "Pinhole:image_from_camera", None)
        P = _mat(pin[0])
        np.testing.assert_allclose(P, rerun_pinhole_matrix(K), atol=1e-4)
        np.testing.assert_allclose(P[:2, 2], K[:2, 2] + 0.5, atol=1e-4)  # rerun's pixel centres
        np.testing.assert_allclose(P[:2, :2], K[:2, :2], atol=1e-4)
        [(_, res)] = _rows(ch, ent, "Pinhole:resolution", None)
        assert res == [[W, H]]
        assert all(static for static, _ in ch[ent])
    # the current camera follows the frames; frame 2 has no pose (its transform is cleared)
    assert [f for f, _ in _rows(ch, "world/cam", "Transform3D:translation")] == [0, 1]
    assert [f for f, _ in _rows(ch, "world/cam", "Clear:is_recursive")] == [2]
    outline = _rows(ch, "world/pattern/outline", "LineStrips3D:strips", None)
    strip = np.array(outline[0][1][0])
    assert strip.shape == (13, 3)  # closed
    np.testing.assert_allclose(np.linalg.norm(strip[:, :2], axis=1), RADIUS_MM, rtol=1e-5)


def test_results_rms_and_logs(rrd: Path) -> None:
    ch = _chunks(rrd)
    [(_, text)] = _rows(ch, "results/camera", "TextDocument:text", None)
    assert "| fx (px) | 200.000 |" in text[0] and "capture_0002.png | no" in text[0]
    for name, value in {"fx": 200.0, "fy": 200.0, "cx": 79.5, "cy": 59.5, "k1": 0.01, "rms_px": 0.05}.items():
        [(when, v)] = _rows(ch, f"results/intrinsics/{name}", "Scalars:scalars", None)
        assert when is None and v == [pytest.approx(value)]
    rms = _rows(ch, "results/rms/per_iteration", "Scalars:scalars", "iteration")
    assert [i for i, _ in rms] == [0, 1, 2]
    assert [v[0] for _, v in rms] == pytest.approx(RMS_HISTORY)
    per_view = _rows(ch, "results/rms/per_view", "Scalars:scalars")
    assert [f for f, _ in per_view] == [0, 1]
    logs = [(f, t[0]) for f, t in _rows(ch, "log", "TextLog:text")]
    assert (2, "capture_0002.png: no features (pattern cut by the image border)") in logs
    assert any(t == f"warning: {WARNING}" for _, t in logs)
    assert any(t.startswith("step solve: done") for _, t in logs)
    [(_, info)] = _rows(ch, "session/info", "TextDocument:text", None)
    assert "seed | 7" in info[0] and "labtool run synthetic.toml --headless" in info[0]
    assert RrdReader(str(rrd)).blueprints()  # the saved layout


def test_summary(rrd: Path) -> None:
    s = summarize_recording(rrd)
    assert s["n_frames"] == 3 and s["frame_range"] == [0, 2] and s["n_frames_with_features"] == 2
    assert s["n_poses"] == 2 and s["has_results"] and s["has_blueprint"]
    assert s["intrinsics"]["fx"] == pytest.approx(200.0) and s["rms_history"] == pytest.approx(RMS_HISTORY)
    assert s["n_warnings"] == 1
    assert s["properties"]["seed"] == 7 and s["properties"]["session"] == "synth"
    assert {"timelines", "entities"} <= set(s) and {"frame", "iteration", "time"} <= set(s["timelines"])
    text = format_summary(s)
    assert "3 images on timeline 'frame' (0..2)" in text and "fx 200.00" in text
    json.dumps(s)  # JSON-ready


def test_recording_without_results(tmp_path: Path) -> None:
    root = _build_session(tmp_path, with_results=False)
    s = summarize_recording(write_recording(root, tmp_path / "out.rrd"))
    assert s["n_frames"] == 3 and s["n_poses"] == 0 and not s["has_results"]
    assert "no calibration results" in format_summary(s)


@pytest.fixture
def cli() -> typer.Typer:
    app = typer.Typer()
    register(app)
    return app


def test_review_without_display(cli: typer.Typer, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    root = _build_session(tmp_path)
    assert not (root / RECORDING_FILE).exists()
    r = CliRunner().invoke(cli, ["review", str(root)])
    assert r.exit_code == 0, r.output
    assert (root / RECORDING_FILE).is_file()  # regenerated first
    assert "3 images on timeline 'frame'" in r.output and "2 camera frustums" in r.output
    assert "no display here" in r.output
    serve = "rerun --serve-web --bind 127.0.0.1 --web-viewer-port 9090 --port 9091"
    assert f"{serve} {root.resolve() / RECORDING_FILE}" in r.output
    assert "http://127.0.0.1:9090" in r.output


def test_review_falls_back_when_the_viewer_fails(
    cli: typer.Typer, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = _build_session(tmp_path)
    args = tmp_path / "args.txt"
    fake = tmp_path / "rerun"
    fake.write_text(f'#!/bin/sh\necho "$@" > {args}\necho "winit EventLoopError: no display" >&2\nexit 1\n')
    fake.chmod(0o755)
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(review_cli, "_rerun_executable", lambda: fake)
    r = CliRunner().invoke(cli, ["review", str(root)])
    assert r.exit_code == 0, r.output
    assert args.read_text().split() == ["--bind", "127.0.0.1", str(root.resolve() / RECORDING_FILE)]
    assert "native viewer failed to start" in r.output and "winit EventLoopError" in r.output
    assert "3 images on timeline 'frame'" in r.output


def test_record_regenerates(cli: typer.Typer, tmp_path: Path) -> None:
    root = _build_session(tmp_path)
    r = CliRunner().invoke(cli, ["record", str(root)])
    assert r.exit_code == 0, r.output
    rrd = root / RECORDING_FILE
    assert str(rrd) in r.output and "MB" in r.output
    assert summarize_recording(rrd)["n_frames"] == 3
    assert not [p for p in os.listdir(root) if p.endswith(".tmp")]  # written atomically


def test_record_rejects_a_non_session_folder(cli: typer.Typer, tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["record", str(tmp_path)])
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("labtool: error:") and "not a labtool session" in lines[0]


# ---------------------------------------------------------------------------------------------
# Failures: typed errors naming the file, and no session left "done" without its recording


def test_malformed_features_give_a_recording_error(cli: typer.Typer, tmp_path: Path) -> None:
    root = _build_session(tmp_path)
    bad = root / "features" / "capture_0001.json"
    bad.write_text(json.dumps({"ok": True, "vertices": [[1.0, 2.0, 3.0]], "edge_points": []}))
    with pytest.raises(RecordingError, match=r"capture_0001\.json: vertices has shape \(1, 3\)"):
        write_recording(root)
    r = CliRunner().invoke(cli, ["record", str(root)])
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("labtool: error:") and "capture_0001.json" in lines[0]
    assert not (root / RECORDING_FILE).exists()
    assert not [p for p in os.listdir(root) if p.endswith(".tmp")]


def test_a_pattern_without_recorder_is_recorded_as_frames(tmp_path: Path) -> None:
    root = _build_session(tmp_path, with_results=False)
    recipe = "[recipe]\nname = 'x'\n\n[[steps]]\nkind = 'capture_views'\nid = 'capture'\n"
    recipe += "pattern = 'chessboard'\n"
    (root / "recipe.toml").write_text(recipe)
    rrd = write_recording(root, tmp_path / "out.rrd")
    s = summarize_recording(rrd)
    assert s["n_frames"] == 3 and s["n_frames_with_features"] == 0
    logs = [t[0] for _, t in _rows(_chunks(rrd), "log", "TextLog:text")]
    assert any("no recorder for the pattern 'chessboard'" in t for t in logs)


SHORT_RECIPE = """
[recipe]
name = "print-only"

[[steps]]
kind = "print_pattern"
id = "print"
circumradius_mm = 40.0
"""


def test_a_run_whose_recording_fails_is_not_done(cli: typer.Typer, tmp_path: Path) -> None:
    from labtool import runner
    from labtool.recipe import HeadlessAnswerer

    (tmp_path / "r.toml").write_text(SHORT_RECIPE)
    plan = runner.new_session(tmp_path / "r.toml", tmp_path / "s", "sim-small", name="rec")
    root = plan.session.root
    (root / RECORDING_FILE).mkdir()  # the recording cannot be moved into place
    out = runner.run_recipe(plan, answerer=HeadlessAnswerer(), subscribers=[])
    assert out.stop.exit_status == "fail" and isinstance(out.error, RecordingError)
    assert "cannot write the recording" in str(out.error) and "labtool record" in str(out.error)
    assert out.recording is None
    s = json.loads((root / "session.json").read_text())
    assert s["status"] == "failed" and "cannot write the recording" in s["reason"]
    assert s["steps"]["print"]["state"] == "done"  # the results are kept
    assert not [p for p in os.listdir(root) if p.endswith(".tmp")]

    (root / RECORDING_FILE).rmdir()
    r = CliRunner().invoke(cli, ["record", str(root)])
    assert r.exit_code == 0, r.output
    assert json.loads((root / "session.json").read_text())["status"] == "done"
    info = _rows(_chunks(root / RECORDING_FILE), "session/info", "TextDocument:text", None)
    assert "| status | done" in info[0][1][0]  # the recording shows the session as it now is
