"""Bad answers, damaged sessions and interrupted stores: clear errors, nothing lost."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from labtool import runner
from labtool.cli import app
from labtool.errors import RecipeError, SessionError
from labtool.recipe import HeadlessAnswerer
from labtool.session import Session

ROOT = Path(__file__).resolve().parents[2]
RECIPE = ROOT / "recipes" / "dodecagon-intrinsics.toml"
cli = CliRunner()

SHORT = RECIPE.read_text().replace("count = 12", "count = 6").replace("min_usable = 6", "min_usable = 4")


def _one_line_error(r, code: int, *, after_progress: bool = False) -> str:
    """The error line (the run's progress lines, also on stderr, may come before it)."""
    assert r.exit_code == code, (r.exit_code, r.stdout, r.stderr)
    assert "Traceback" not in r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert after_progress or len(lines) == 1
    assert lines[-1].startswith("labtool: error: ")
    return lines[-1]


def test_unknown_profile_is_one_line_and_makes_no_session(tmp_path):
    line = _one_line_error(
        cli.invoke(
            app, ["run", str(RECIPE), "--headless", "--devices", "nope", "--session-dir", str(tmp_path)]
        ),
        2,
    )
    assert "nope" in line
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("answers", "expected"),
    [
        ("print = 5\n", "grouped by step"),
        ('[print]\nscale_bar_mm = "long"\n', "expected a float"),
        ("[print]\nscale_bar_mm = nan\n", "finite"),
        ("[print]\nscale_bar_mm = 150.0\n", "outside"),
    ],
)
def test_bad_answers_are_refused(tmp_path, answers, expected):
    f = tmp_path / "answers.toml"
    f.write_text(answers)
    r = cli.invoke(
        app,
        [
            "run",
            str(RECIPE),
            "--headless",
            "--devices",
            "sim-small",
            "--answers",
            str(f),
            "--session-dir",
            str(tmp_path / "s"),
            "--name",
            "x",
            "--no-record",
        ],
    )
    line = _one_line_error(r, 2, after_progress=True)
    assert expected in line
    if (tmp_path / "s" / "x").exists():  # refused at the prompt: nothing half-done is marked done
        s = json.loads((tmp_path / "s" / "x" / "session.json").read_text())
        assert s["steps"]["print"]["state"] == "failed"


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("[1, 2]", "a JSON object was expected"),
        ('{"format": 1}', "damaged"),
        ("{not json", "unreadable"),
    ],
)
def test_damaged_session_files_give_session_errors(tmp_path, content, expected):
    (tmp_path / "session.json").write_text(content)
    with pytest.raises(SessionError, match=expected):
        Session.open(tmp_path)
    for cmd in ("review", "resolve", "record"):
        assert expected in _one_line_error(cli.invoke(app, [cmd, str(tmp_path)]), 2)


def _run(tmp_path: Path, answers: dict | None = None, name: str = "s"):
    (tmp_path / "r.toml").write_text(
        SHORT.replace('accept = "auto"', 'accept = "prompt"') if answers else SHORT
    )
    plan = runner.new_session(tmp_path / "r.toml", tmp_path, "sim-small", seed=3, name=name)
    out = runner.run_recipe(plan, answerer=HeadlessAnswerer(answers or {}), subscribers=[], record=False)
    return plan.session, out


def test_operator_rejected_views_are_left_out_of_the_solve(tmp_path):
    session, out = _run(tmp_path, {"capture": {"accept_0": False, "accept_3": False}})
    assert out.stop.exit_status == "success", out.stop.reason
    cal = session.read_result("calibration.json")
    files = [v["file"] for v in cal["views"]]
    assert "capture_0000.png" not in files and "capture_0003.png" not in files and len(files) == 4
    assert session.step_state("capture")["usable"] == 4


def test_resume_adopts_an_unrecorded_frame_and_retakes_a_lost_one(tmp_path):
    session, out = _run(tmp_path)
    assert out.stop.exit_status == "success"
    ref = session.read_result("calibration.json")
    # Forge the state of a crash: frame 2's record is in the JSON but its file is gone, frame 4
    # is on disk but not recorded, and the capture step never finished.
    s = Session.open(session.root)
    (s.root / "frames" / "capture_0002.png").unlink()
    s.data["frames"] = [f for f in s.data["frames"] if f["file"] != "capture_0004.png"]
    for step in ("capture", "solve", "save"):
        s.data["steps"][step] = {"state": "running"} if step == "capture" else {"state": "pending"}
    s.data["status"] = "failed"
    s.save()
    (s.root / "features" / "capture_0004.json").unlink()
    plan = runner.resume_session(s.root)
    out = runner.run_recipe(plan, answerer=HeadlessAnswerer(), subscribers=[], record=False)
    assert out.stop.exit_status == "success", out.stop.reason
    s = Session.open(session.root)
    assert [f["file"] for f in s.data["frames"]] == [f"capture_{i:04d}.png" for i in range(6)]
    assert s.data["frames"][4]["meta"].get("adopted") is True
    assert any("capture_0002.png" in w["message"] and "missing" in w["message"] for w in s.data["warnings"])
    # the re-taken frame is the same picture (seeded sim noise), so the calibration is unchanged
    assert s.read_result("calibration.json")["K"] == ref["K"]


def test_prompt_without_answer_in_headless_mode(tmp_path):
    (tmp_path / "r.toml").write_text(SHORT)
    plan = runner.new_session(tmp_path / "r.toml", tmp_path, "sim-small", seed=3, name="p")
    out = runner.run_recipe(plan, answerer=HeadlessAnswerer(use_defaults=False), subscribers=[], record=False)
    assert out.stop.exit_status == "fail"
    assert isinstance(out.error, RecipeError) and "has no answer in headless mode" in str(out.error)
