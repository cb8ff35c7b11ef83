"""``labtool pattern concentric|intersecting-circles``, ``labtool calibrate concentric|
intersecting-circles|lines`` and ``labtool undistort``: outputs, JSON schema, exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from labtool import geometry as g
from labtool.cli import app
from labtool.cli.undistort import register
from labtool.imageio import read_image, write_image_atomic
from labtool.patterns.circles import concentric_layout
from labtool.sim.datasets import target_views
from labtool.sim.render import RenderSettings

runner = CliRunner()


def _one_error_line(result) -> str:
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("labtool: error: ") and "Traceback" not in result.output
    return lines[0]


@pytest.fixture(scope="module")
def concentric_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("concentric")
    vs = target_views(concentric_layout(), 4, 41, settings=RenderSettings(), feature="contour", clutter=False)
    for i, f in enumerate(vs.frames):
        write_image_atomic(d / f"view_{i:02d}.png", f.image)
    return d, vs.camera


def test_pattern_files(tmp_path):
    r = runner.invoke(app, ["pattern", "concentric", "-o", str(tmp_path / "c.pdf"), "--ratio", "2.5"])
    assert r.exit_code == 0, r.stderr
    assert (tmp_path / "c.pdf").read_bytes().startswith(b"%PDF")
    assert "r = 24 / 60 mm (annulus) on a4" in r.stdout
    r = runner.invoke(
        app, ["pattern", "intersecting-circles", "-o", str(tmp_path / "i.svg"), "--style", "outlines"]
    )
    assert r.exit_code == 0, r.stderr
    assert "<circle" in (tmp_path / "i.svg").read_text()
    r = runner.invoke(
        app,
        [
            "pattern",
            "concentric",
            "-o",
            str(tmp_path / "d.png"),
            "--display",
            "800x600",
            "--pixel-pitch-mm",
            "0.25",
        ],
    )
    assert r.exit_code == 0, r.stderr
    img = read_image(tmp_path / "d.png")
    assert img.shape == (600, 800) and img[300, 400] == 255 and img.min() == 0  # white centre, black ring


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["intersecting-circles", "--centre-distance-mm", "120"], "do not cross"),
        (["concentric", "--ratio", "1.0"], "ratio must exceed"),
        (["concentric", "--outer-radius-mm", "150"], "does not fit on a4"),
        (["concentric", "--display", "800x600"], "needs --pixel-pitch-mm"),
        (["concentric", "--style", "dots"], "unknown style"),
    ],
)
def test_pattern_errors(tmp_path, args, needle):
    r = runner.invoke(app, ["pattern", *args, "-o", str(tmp_path / "x.png")])
    assert r.exit_code == 2
    assert needle in _one_error_line(r)


def test_calibrate_concentric_json(concentric_dir, tmp_path):
    d, cam = concentric_dir
    out = tmp_path / "cam.json"
    r = runner.invoke(app, ["calibrate", "concentric", str(d), "--json", str(out), "-q"])
    assert r.exit_code == 0, r.output + r.stderr
    data = json.loads(out.read_text())
    assert data["method"] == "concentric" and data["image_size"] == [1280, 960]
    assert np.array(data["K"]).shape == (3, 3) and len(data["dist"]) == 5
    assert {"fx", "fy", "cx", "cy", "k1"} <= set(data["std"])
    assert [v["used"] for v in data["views"]] == [True] * 4
    assert data["pattern"]["outer_radius_mm"] == 60.0 and data["generated_by"]["labtool"]
    assert abs(data["K"][0][0] / cam.K[0, 0] - 1) < 5e-3
    assert "fx" in r.output and "RMS residual" in r.output


def test_calibrate_intersecting_on_concentric_images_fails(concentric_dir):
    d, _ = concentric_dir
    r = runner.invoke(app, ["calibrate", "intersecting-circles", str(d), "-q"])
    assert r.exit_code == 3
    line = _one_error_line(r)
    assert "0 of 4 images show the whole intersecting-circles pattern" in line and "view_00.png" in line


def test_calibrate_bad_input(tmp_path):
    r = runner.invoke(app, ["calibrate", "concentric", str(tmp_path / "nope")])
    assert r.exit_code == 2 and "no such file or folder" in _one_error_line(r)
    rng = np.random.default_rng(0)
    for i in range(3):
        write_image_atomic(tmp_path / f"noise_{i}.png", rng.integers(0, 255, (240, 320), dtype=np.uint8))
    r = runner.invoke(app, ["calibrate", "concentric", str(tmp_path), "-q"])
    assert r.exit_code == 3 and "0 of 3 images" in _one_error_line(r)
    r = runner.invoke(app, ["calibrate", "intersecting-circles", str(tmp_path), "--solver", "cubic"])
    assert r.exit_code == 2 and "unknown solver" in _one_error_line(r)


@pytest.fixture(scope="module")
def lines_case(tmp_path_factory):
    """One extended-edge view, k1 = -0.2, and a camera JSON with the true K."""
    from labtool.patterns.dodecagon import dodecagon_layout
    from labtool.sim.datasets import default_camera
    from labtool.sim.render import render_exposures
    from labtool.sim.views import target_scene

    d = tmp_path_factory.mktemp("lines")
    cam = default_camera(k1=-0.2)
    z = np.array([0.0, 0.0, 1.0])
    R = (
        g.rotation_about(np.array([0.2, 1.0, 0.0]), np.deg2rad(8))
        @ np.diag([1.0, -1, -1])
        @ g.rotation_about(z, 1.45)
    )
    scene = target_scene(dodecagon_layout(80.0, extended_edges=True), R, np.array([-2.0, 4.0, 228.0]))
    frame = render_exposures(
        scene, cam, np.eye(3), np.zeros(3), [RenderSettings()], np.random.default_rng(1)
    )[0]
    write_image_atomic(d / "ext.png", frame.image)
    (d / "cam.json").write_text(json.dumps({"K": cam.K.tolist(), "dist": [0] * 5, "image_size": [1280, 960]}))
    return d, cam


def test_calibrate_lines_and_undistort(lines_case, tmp_path):
    d, _cam = lines_case
    out = tmp_path / "lines.json"
    r = runner.invoke(
        app,
        ["calibrate", "lines", str(d / "ext.png"), "--camera", str(d / "cam.json"), "--json", str(out), "-q"],
    )
    assert r.exit_code == 0, r.output + r.stderr
    data = json.loads(out.read_text())
    assert data["method"] == "lines" and data["views"][0]["used"]
    st = data["straightness_rms_px"]
    assert st["before"] / st["after_opencv"] > 10 and abs(data["dist"][0] / -0.2 - 1) < 0.05
    assert set(data["distortion_model"]["identifiable"]) == {"k1", "k2", "p1+s1", "p2+s2"}
    assert "straightness RMS" in r.output
    # labtool undistort (registered on a bare app here; the lead wires it into labtool.cli)
    local = typer.Typer()
    local.callback()(lambda: None)
    register(local)
    res = runner.invoke(
        local, ["undistort", str(d / "ext.png"), "-m", str(out), "-o", str(tmp_path / "u"), "--check", "-q"]
    )
    assert res.exit_code == 0, res.output + res.stderr
    before, after = (float(x) for x in res.stdout.split("straightness ")[1].replace(" px", "").split("->"))
    assert before / after > 10
    assert read_image(tmp_path / "u" / "ext.png").shape == (960, 1280)
    res = runner.invoke(
        local,
        ["undistort", str(d / "ext.png"), "-m", str(d / "cam.json"), "-o", str(tmp_path), "--use", "book"],
    )
    assert res.exit_code == 2 and "no line-based distortion model" in _one_error_line(res)


def test_recipe_steps_dispatch_on_the_method(concentric_dir, lines_case, tmp_path):
    """The recipe engine's print / detect / solve runners for the new patterns and methods."""
    from labtool.recipe.context import HeadlessAnswerer, RunContext
    from labtool.recipe.schema import parse_recipe
    from labtool.recipe.steps import _detect_and_store, run_print_pattern, run_solve
    from labtool.session import Session
    from recipes import shipped_recipes

    names = {p.name for p in shipped_recipes()}
    assert {"concentric-intrinsics.toml", "circles-intrinsics.toml", "distortion-lines.toml"} <= names
    text = (
        '[recipe]\nname = "t"\n[[steps]]\nkind = "print_pattern"\nid = "print"\npattern = "concentric"\n'
        'confirm_scale = false\noutput = "p.svg"\n[[steps]]\nkind = "capture_views"\nid = "capture"\n'
        'pattern = "concentric"\ncount = 2\nmin_usable = 2\n[[steps]]\nkind = "solve"\nid = "solve"\n'
        'method = "concentric"\n[[steps]]\nkind = "capture_views"\nid = "lines"\npattern = "extended-edges"\n'
        'count = 1\nmin_usable = 1\n[[steps]]\nkind = "solve"\nid = "solve_lines"\nmethod = "lines"\n'
        'views_from = "lines"\n'
    )
    recipe = parse_recipe(text)
    session = Session.create(tmp_path, tmp_path / "r.toml", text, "t", profile="none", seed=0)
    events = []
    ctx = RunContext(session, None, "run", events.append, HeadlessAnswerer(use_defaults=True))
    info = run_print_pattern(ctx, recipe.step("print"))
    session.set_step("print", "done", **info)
    assert info["layout"]["outer_radius_mm"] == 60.0 and (session.root / "p.svg").is_file()
    d, _ = concentric_dir
    for i, f in enumerate(sorted(d.glob("*.png"))[:2]):
        rec = session.add_frame("capture", i, read_image(f))
        assert _detect_and_store(ctx, recipe.step("capture"), rec)
    assert session.read_features(rec)["ok"] and len(session.read_features(rec)["edge_points"]) == 2
    out = run_solve(ctx, recipe.step("solve"))
    assert out["used_views"] == 2 and session.read_result("calibration.json")["method"] == "concentric"
    ld, _ = lines_case
    rec = session.add_frame("lines", 0, read_image(ld / "ext.png"))
    assert _detect_and_store(ctx, recipe.step("lines"), rec)
    out = run_solve(ctx, recipe.step("solve_lines"))
    assert out["straightness_before_px"] / out["rms_px"] > 5  # the book's model, no K
    assert {e.name for e in events} >= {"features_found", "result"}
