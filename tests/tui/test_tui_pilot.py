"""The TUI driven end to end with Pilot on the simulated lab (half resolution, seed 0).

Each run is compared with the headless engine on the same profile, scale and seed: the TUI is
one more subscriber of the same engine, so the camera model must be the same to the bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from textual.widgets import Input, Label

from devices.profiles import load_profile
from devices.sweep import gimbal_positions
from labtool import runner
from labtool.recipe import HeadlessAnswerer
from labtool.recipe import events as ev
from labtool.session import Session
from labtool.tui import make_app
from labtool.tui.screens.prompts import NumberDialog
from labtool.tui.screens.results import ResultsScreen
from labtool.tui.screens.run import RunScreen
from labtool.tui.widgets.coverage import CoverageMap
from labtool.tui.widgets.step_list import StepList
from labtool.tui.widgets.views_table import ViewsTable
from recipes import shipped_recipes

pytestmark = pytest.mark.asyncio

SCALE = 0.5
SEED = 0
SWEEP_RECIPE = next(p for p in shipped_recipes() if p.name == "dodecagon-intrinsics.toml")
MANUAL_RECIPE = Path(__file__).with_name("dodecagon-manual.toml")
MANUAL_POSES = gimbal_positions(6, (25.0, 50.0))  # where the "operator" holds the board, view by view


async def wait_for(pilot, condition: Callable[[], bool], timeout: float, what: str) -> None:
    """Let the app run until ``condition()`` holds (fails the test after ``timeout`` s)."""
    t0 = time.monotonic()
    while not condition():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        await pilot.pause(0.05)


def results_shown(app) -> bool:
    """The results screen is up and has read the session."""
    return isinstance(app.screen, ResultsScreen) and app.screen.results is not None


async def answer_scale_prompt(pilot, app) -> None:
    """The print step asks for the measured scale bar: a value out of range is refused, then 100."""
    await wait_for(
        pilot,
        lambda: isinstance(app.screen, NumberDialog) and app.screen.query(Input),
        60,
        "the scale prompt",
    )
    dialog = app.screen
    dialog.query_one(Input).value = ""
    await pilot.press(*"150", "enter")
    await pilot.pause()
    assert app.screen is dialog, "an answer outside [80, 120] must not be accepted"
    assert "80" in str(dialog.query_one("#error", Label).content)
    dialog.query_one(Input).value = ""
    await pilot.press(*"100", "enter")
    await wait_for(pilot, lambda: not isinstance(app.screen, NumberDialog), 10, "the dialog to close")


def headless_run(recipe: Path, root: Path, answerer_for=None, profile="sim") -> tuple[dict, Session]:
    """The same recipe through the headless engine; returns the calibration and the session."""
    plan = runner.new_session(recipe, root, profile, seed=SEED, sim_scale=SCALE, command="test")
    devs = runner.build_run_devices(plan)
    answerer = answerer_for(devs) if answerer_for else HeadlessAnswerer()
    out = runner.run_recipe(plan, answerer=answerer, subscribers=[], devices=devs, record=False)
    assert out.stop.exit_status == "success", out.stop.reason
    return plan.session.read_result("calibration.json"), plan.session


class PosingAnswerer(HeadlessAnswerer):
    """Headless stand-in for the operator of a manual capture: poses the board, then captures."""

    def __init__(self, devs) -> None:
        super().__init__()
        self.lab = devs.lab

    def answer(self, prompt: ev.Prompt):
        if prompt.key.startswith("capture_"):
            self.lab.set_axes(MANUAL_POSES[int(prompt.key.split("_")[1])])
            return True, "operator"
        return super().answer(prompt)


def assert_same_camera(tui: dict, headless: dict) -> None:
    np.testing.assert_allclose(np.asarray(tui["K"]), np.asarray(headless["K"]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(tui["dist"]), np.asarray(headless["dist"]), rtol=0, atol=1e-12)
    assert tui["rms_px"] == pytest.approx(headless["rms_px"], abs=1e-12)


@pytest.mark.slow
async def test_rig_sweep_recipe_end_to_end(tmp_path: Path) -> None:
    """Prompts answered (with validation), the rig sweep captured, the solve run in the background
    while the live preview keeps updating, the results screen opened: the same K as headless."""
    app = make_app("sim", SWEEP_RECIPE, tmp_path / "tui", sim_scale=SCALE, seed=SEED, record=False,
                   preview_interval_s=1.0, user_recipe_dir=tmp_path / "no-user-recipes")  # fmt: skip
    async with app.run_test(size=(80, 24)) as pilot:
        await answer_scale_prompt(pilot, app)
        run = app.run_screen
        assert isinstance(run, RunScreen)
        await wait_for(pilot, lambda: results_shown(app), 150, "the results screen")
        steps = run.query_one(StepList)
        assert [r.state for r in steps.rows] == ["done"] * 4
        assert run.query_one(ViewsTable).accepted == 12
        assert len(run.query_one(CoverageMap).polygons) == 12
        answers = [e for e in run.events if isinstance(e, ev.Answer)]
        assert [(a.key, a.value, a.source) for a in answers] == [("scale_bar_mm", 100.0, "operator")]
        assert run.live_frames.get("solve", 0) >= 1, "the live preview must keep updating during the solve"
        assert run.live_frames.get("capture", 0) == 0, "no live grabs while the rig sweeps"
        results = app.screen
        tui_cal = results.results["calibration"]
        first = results.query_one("#residual-table").first_file()
        worst = max((v for v in tui_cal["views"] if v["used"]), key=lambda v: v["rms_px"])
        assert first == worst["file"], "the worst view comes first"
        root = run.session_root
    headless, _ = headless_run(SWEEP_RECIPE, tmp_path / "headless")
    assert_same_camera(tui_cal, headless)
    stored = Session.open(root)
    assert stored.data["status"] == "done"
    assert len(list((root / "frames").glob("*.png"))) == 12


@pytest.mark.slow
async def test_manual_capture_by_key_and_auto(tmp_path: Path) -> None:
    """Manual mode: the operator poses the board; views 1-3 are captured with ``c`` (auto-capture
    off), then ``a`` turns auto-capture on and views 4-6 are captured once the pattern is steady
    in a new pose; a pose already covered is not auto-captured. The result equals the headless
    run with the same poses."""
    app = make_app("sim", MANUAL_RECIPE, tmp_path / "tui", sim_scale=SCALE, seed=SEED, record=False,
                   live_preview="capture", preview_interval_s=0.2, auto_capture=False,
                   user_recipe_dir=tmp_path / "no-user-recipes")  # fmt: skip
    async with app.run_test(size=(80, 24)) as pilot:
        await answer_scale_prompt(pilot, app)
        run = app.run_screen
        for i, pose in enumerate(MANUAL_POSES):
            await wait_for(
                pilot,
                lambda i=i: (
                    run.pending_capture is not None and run.pending_capture.prompt.key == f"capture_{i}"
                ),
                60,
                f"the capture prompt of view {i + 1}",
            )
            if i == 3:  # auto-capture on; the board still in the pose of view 3: steady, but not new
                await pilot.press("a")
                assert run.auto_capture
                shown = run.live_frames.get("capture", 0)
                await wait_for(
                    pilot, lambda s=shown: run.live_frames.get("capture", 0) >= s + 4, 30, "frames"
                )
                assert run.pending_capture is not None, "a pose already captured must not be auto-captured"
            run.devices.lab.set_axes(pose)  # the operator moves the board
            if i < 3:
                await pilot.press("c")
        await wait_for(pilot, lambda: results_shown(app), 150, "the results screen")
        sources = [e.source for e in run.events if isinstance(e, ev.Answer) and e.key.startswith("capture_")]
        assert sources == ["operator"] * 3 + ["auto-capture"] * 3
        tui_cal = app.screen.results["calibration"]
    headless, _ = headless_run(MANUAL_RECIPE, tmp_path / "headless", answerer_for=PosingAnswerer)
    assert_same_camera(tui_cal, headless)


@pytest.mark.slow
async def test_rig_fault_mid_capture_notifies_and_session_resumes(tmp_path: Path) -> None:
    """A hard-limit alarm halfway through the 4th move (GRBL emulator fault): an error
    notification with the operator-level message, the capture step not done, the frames kept;
    resuming headless completes the session."""
    prof = load_profile("sim")
    faulty = prof.model_copy(update={"rig": prof.rig.model_copy(update={"faults": ["alarm@4"]})})
    app = make_app(faulty, SWEEP_RECIPE, tmp_path, sim_scale=SCALE, seed=SEED, record=False,
                   live_preview="off", user_recipe_dir=tmp_path / "no-user-recipes")  # fmt: skip
    async with app.run_test(size=(80, 24)) as pilot:
        await answer_scale_prompt(pilot, app)
        run = app.run_screen
        await wait_for(pilot, lambda: run.finished and not run.running, 60, "the run to fail")
        assert run.finished == "fail"
        errors = [(title, msg) for sev, title, msg in app.notices if sev == "error"]
        assert errors and errors[0][0] == "step capture failed"
        assert "ALARM:1" in errors[0][1] and "Hard limit" in errors[0][1]
        assert isinstance(app.screen, RunScreen), "the app stays up on the run screen"
        assert run.query_one(StepList).state_of("capture") == "failed"
        root = run.session_root
    s = Session.open(root)
    assert s.step_state("capture")["state"] == "failed"
    assert s.data["status"] == "failed"
    kept = len(s.frames("capture"))
    assert 1 <= kept < 12
    assert len(list((root / "frames").glob("*.png"))) == kept
    plan = runner.resume_session(root)
    assert plan.sim_scale == SCALE and plan.resumed
    out = runner.run_recipe(plan, answerer=HeadlessAnswerer(), subscribers=[], record=False)
    assert out.stop.exit_status == "success", out.stop.reason
    s = Session.open(root)
    assert s.data["status"] == "done"
    assert [s.step_state(k)["state"] for k in ("print", "capture", "solve", "save")] == ["done"] * 4
    assert len(s.frames("capture")) == 12


async def test_stop_key_halts_the_sweep_and_keeps_the_session_resumable(tmp_path: Path) -> None:
    """``x`` during the rig sweep stops the rig and cancels the run; the session is resumable."""
    app = make_app("sim", SWEEP_RECIPE, tmp_path, sim_scale=SCALE, seed=SEED, record=False,
                   live_preview="off", user_recipe_dir=tmp_path / "no-user-recipes")  # fmt: skip
    async with app.run_test(size=(80, 24)) as pilot:
        await answer_scale_prompt(pilot, app)
        run = app.run_screen
        await wait_for(pilot, lambda: run.query_one(ViewsTable).accepted >= 2, 60, "two views")
        await pilot.press("x")
        await wait_for(pilot, lambda: not run.running, 30, "the run to stop")
        assert run.finished == "abort"
        assert run.query_one(StepList).state_of("capture") == "cancelled"
        assert sum(sev == "warning" and title == "stop" for sev, title, _ in app.notices) == 1
        root = run.session_root
        await pilot.press("escape")  # back home: the stopped session is listed, resumable
        await wait_for(pilot, lambda: type(app.screen).__name__ == "HomeScreen", 10, "the home screen")
        assert [(e.root, e.status, e.resumable) for e in app.screen.sessions] == [(root, "cancelled", True)]
    s = Session.open(root)
    assert s.data["status"] == "cancelled"
    assert s.step_state("capture")["state"] == "cancelled"
    assert 2 <= len(s.frames("capture")) < 12


async def test_home_lists_recipes_devices_and_sessions(tmp_path: Path) -> None:
    """The home screen lists the shipped and user recipes (an invalid one with its error), the
    sim profile's devices as simulated, and the sessions with their outcome; ? opens help."""
    user = tmp_path / "recipes"
    user.mkdir()
    (user / "broken.toml").write_text("[recipe]\nname = 'broken'\n")
    (user / "mine.toml").write_text(MANUAL_RECIPE.read_text())
    Session.create(tmp_path / "sessions", SWEEP_RECIPE, "", "dodecagon-intrinsics", profile="sim", seed=0)
    app = make_app("sim", None, tmp_path / "sessions", user_recipe_dir=user)
    async with app.run_test(size=(80, 24)) as pilot:
        home = app.screen
        await pilot.pause()
        names = [(r.name, r.source, bool(r.error)) for r in home.recipes]
        assert ("dodecagon-intrinsics", "shipped", False) in names
        assert ("dodecagon-manual", "user", False) in names
        assert ("broken", "user", True) in names
        assert {d.role: d.status for d in home.device_rows} == {
            "camera": "simulated", "projector": "simulated", "rig": "simulated"
        }  # fmt: skip
        assert [s.status for s in home.sessions] == ["running"]
        await pilot.press("question_mark")
        assert type(app.screen).__name__ == "HelpScreen"
        await pilot.press("escape")
        assert app.screen is home
