"""Snapshots of the home, run and results screens at 80x24 and 160x48.

No engine runs here: the screens show a session store built by :func:`build_store` (synthetic
frames, features and a calibration with fixed numbers and times), so every pixel is
deterministic. The run screen is the resume view of the failed session (stored views in the
table, the coverage map and the preview), the results screen that of the finished one.
Update with ``pytest tests/tui/test_tui_snapshots.py --snapshot-update`` only after looking at
the SVGs.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from labtool.recipe.steps import opencv_yaml
from labtool.session import Session
from labtool.tui import make_app
from recipes import shipped_recipes

RECIPE = next(p for p in shipped_recipes() if p.name == "dodecagon-intrinsics.toml")
CREATED = 1767268800.0  # 2026-01-01 12:00 UTC
SIZE = (640, 480)
SIZES = {"80x24": (80, 24), "160x48": (160, 48)}


def dodecagon(cx: float, cy: float, radius: float, tilt_deg: float, axis_deg: float) -> np.ndarray:
    """(12, 2) vertices of a regular dodecagon foreshortened by ``tilt_deg`` across ``axis_deg``."""
    a = np.arange(12) * 2 * np.pi / 12
    p = np.c_[np.cos(a), np.sin(a)] * radius
    th = math.radians(axis_deg)
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    p = (p @ R) * [1.0, math.cos(math.radians(tilt_deg))] @ R.T
    return p + np.array([cx, cy])


def frame(vertices: np.ndarray) -> np.ndarray:
    import cv2

    img = np.full((SIZE[1], SIZE[0]), 90, np.uint8)
    c = vertices.mean(axis=0)
    paper = (vertices - c) * 1.5 + c
    cv2.fillPoly(img, [np.round(paper).astype(np.int32)], 225)
    cv2.fillPoly(img, [np.round(vertices).astype(np.int32)], 20)
    return img


VIEWS = [  # cx, cy, radius, tilt, axis
    (220, 170, 70, 30, 0), (420, 170, 65, 45, 60), (320, 250, 75, 25, 120),
    (200, 330, 60, 50, 30), (440, 320, 70, 35, 150), (320, 120, 55, 40, 90),
]  # fmt: skip


def build_store(base: Path) -> None:
    """``base/sessions`` with a finished session and, newer, one whose capture failed."""
    text = RECIPE.read_text()
    rng = np.random.default_rng(7)
    done = Session.create(base / "sessions", RECIPE, text, "dodecagon-intrinsics", profile="sim", seed=0,
                          name="dodecagon-intrinsics-demo")  # fmt: skip
    views, residuals = [], []
    for i, v in enumerate(VIEWS):
        verts = dodecagon(*v)
        rec = done.add_frame("capture", i, frame(verts))
        done.write_features(rec, {"ok": True, "reason": "", "vertices": verts, "edge_points": []})
        res = rng.normal(0, 0.03, (12, 2)) + 0.02 * (verts - [320, 240]) / 320
        residuals.append({"file": rec.file, "vertex_residuals": res, "edge_points": [], "edge_residuals": []})
        rms = float(np.sqrt((res**2).mean()))
        views.append({"file": rec.file, "used": True, "reason": "", "rms_px": rms, "n_points": 24,
                      "tilt_deg": float(v[3])})  # fmt: skip
    views[3].update(used=False, reason="residual 0.41 px is over 4x the median 0.04 px: the pattern moved")
    cal = {
        "method": "dodecagon", "image_size": list(SIZE),
        "K": [[551.2046, 0.0, 320.1183], [0.0, 551.0719, 238.6904], [0.0, 0.0, 1.0]],
        "dist": [-0.0981, -0.0213, 0.00011, -0.00024, 0.0], "rms_px": 0.0368,
        "std": {"fx": 0.21, "fy": 0.2, "cx": 0.18, "cy": 0.16, "k1": 0.0013, "k2": 0.012, "p1": 8e-5,
                "p2": 9e-5},
        "K_linear": [[540.0, 0.0, 318.0], [0.0, 540.0, 240.0], [0.0, 0.0, 1.0]],
        "views": views, "poses": [None] * len(views), "rms_history": [0.5, 0.04, 0.0368],
    }  # fmt: skip
    done.write_result("calibration.json", cal)
    done.write_result("residuals.json", {"views": residuals})
    done.write_result("camera.yaml", opencv_yaml(cal))
    for step in ("print", "capture", "save"):
        done.set_step(step, "done")
    done.set_step("solve", "done", rms_px=cal["rms_px"], used_views=5)
    done.set_status("done")
    done.data["created"] = CREATED
    done.save()

    failed = Session.create(base / "sessions", RECIPE, text, "dodecagon-intrinsics", profile="sim", seed=0,
                            name="dodecagon-intrinsics-stopped")  # fmt: skip
    for i, v in enumerate(VIEWS[:4]):
        verts = dodecagon(*v)
        rec = failed.add_frame("capture", i, frame(verts))
        ok = i != 2
        reason = "" if ok else "the pattern is cut by the image border"
        feats = {"ok": ok, "reason": reason, "vertices": verts if ok else [], "edge_points": []}
        failed.write_features(rec, feats)
    failed.set_step("print", "done", circumradius_mm=80.0)
    reason = "rig sim: ALARM:1 (Hard limit triggered) - home the rig"
    failed.set_step("capture", "failed", reason=reason)
    failed.set_status("failed", reason)
    failed.data["created"] = CREATED + 3600
    failed.save()


@pytest.fixture
def store(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A session store in the working folder (so every path shown is relative), UTC times, and
    only the dodecagon recipe among the shipped ones (others are added as labtool grows)."""
    monkeypatch.setattr("recipes.shipped_recipes", lambda: [RECIPE])
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TZ", "UTC")
    time.tzset()
    build_store(Path("."))
    (tmp_path / "user-recipes").mkdir()
    yield tmp_path
    monkeypatch.undo()
    time.tzset()


def app():
    return make_app("sim", None, Path("sessions"), user_recipe_dir=Path("user-recipes"), autostart=False)


async def settle(pilot) -> None:
    await pilot.app.workers.wait_for_complete()
    await pilot.pause()
    await pilot.app.workers.wait_for_complete()
    await pilot.pause()


@pytest.mark.parametrize("size", SIZES)
def test_home_screen(snap_compare, store, size: str) -> None:
    assert snap_compare(app(), terminal_size=SIZES[size], run_before=settle)


@pytest.mark.parametrize("size", SIZES)
def test_run_screen_resuming_a_failed_session(snap_compare, store, size: str) -> None:
    async def open_failed(pilot) -> None:
        await pilot.press("tab")  # to the sessions; the newest (the failed one) is selected
        await pilot.press("enter")
        await settle(pilot)

    assert snap_compare(app(), terminal_size=SIZES[size], run_before=open_failed)


@pytest.mark.parametrize("size", SIZES)
def test_results_screen(snap_compare, store, size: str) -> None:
    async def open_done(pilot) -> None:
        await pilot.press("tab", "down", "v")
        await settle(pilot)

    assert snap_compare(app(), terminal_size=SIZES[size], run_before=open_done)
