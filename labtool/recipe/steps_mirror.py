"""Step runners of the annular-mirror display calibration (Fu, Zhao, Xia & Liu): load a camera
model, place the mirror (live check), scan the display with Gray codes, solve the display pose.

Like :mod:`labtool.recipe.steps`, runners talk to the operator only through the context and to
the store only through the session; every captured frame is written before it is processed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..errors import DeviceError, InputError, RecipeError
from ..models.camera import CameraModel
from . import events as ev
from .context import RunContext

CAMERA_RESULT = "input_camera.json"


def find_camera_model(source: str, session_parent: Path) -> tuple[Path, CameraModel]:
    """Resolve ``source`` to a camera model.

    ``source`` is a camera JSON (as ``labtool calibrate`` or a session's ``results/camera.json``
    writes it), a session folder, or ``latest``: the newest completed session under
    ``session_parent`` that holds ``results/camera.json``. Raises :class:`InputError`.
    """
    if source == "latest":
        cands = sorted(session_parent.glob("*/results/camera.json"), key=lambda p: p.stat().st_mtime)
        if not cands:
            raise InputError(
                f"no earlier session with a camera model under {session_parent}",
                advice="run the dodecagon-intrinsics recipe first, or give a camera.json",
            )
        path = cands[-1]
    else:
        path = Path(source).expanduser()
        if path.is_dir():
            path = path / "results" / "camera.json"
    if not path.is_file():
        raise InputError(f"{path}: no camera model there", advice="give a camera.json or a session folder")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: not a readable camera model ({exc.__class__.__name__})") from None
    return path, CameraModel.from_dict(data)


def _camera(ctx: RunContext) -> CameraModel:
    return CameraModel.from_dict(ctx.session.read_result(CAMERA_RESULT))


def _truth_meta(frame) -> dict[str, Any]:
    meta: dict[str, Any] = {
        k: v for k, v in frame.metadata.items() if k in ("exposure_ms", "gain", "projector_frame")
    }
    truth = frame.metadata.get("truth")
    if truth is not None and hasattr(truth, "to_dict"):
        meta["truth"] = truth.to_dict()
    return meta


def run_load_camera(ctx: RunContext, step) -> dict[str, Any]:
    """Ask for (or take from the recipe) the camera model and copy it into the session."""
    src = ctx.ask("camera", "Camera model: a camera.json, a session folder, or 'latest'", "str", step.source)
    path, cam = find_camera_model(str(src), ctx.session.root.parent)
    ctx.session.write_result(CAMERA_RESULT, cam.to_dict() | {"source": str(path)})
    ctx.instruct(
        f"Camera model from {path}: fx {cam.fx:.1f}, fy {cam.fy:.1f} px, {cam.image_size[0]}x"
        f"{cam.image_size[1]}"
    )
    return {"source": str(path), "image_size": list(cam.image_size)}


def run_place_mirror(ctx: RunContext, step) -> dict[str, Any]:
    """The operator places the mirror; each attempt is checked live until it passes."""
    from ..mirror.annular import check_mirror_placement
    from ..mirror.solve import SolveOptions

    devs = ctx.devices
    camera, projector = getattr(devs, "camera", None), getattr(devs, "projector", None)
    if camera is None or projector is None:
        raise DeviceError("placing the mirror needs a camera and a display", advice="use a profile with both")
    cam = _camera(ctx)
    radii = (step.outer_radius_mm, step.inner_radius_mm)
    options = SolveOptions(max_pose_angle_deg=step.max_pose_angle_deg)
    ctx.instruct(
        "Lay the annular mirror (a hard-disk platter) on the board with the printed cross, so that "
        f"the camera sees the display in it; keep its pose angle below {step.max_pose_angle_deg:.0f} degrees."
    )
    from devices.sweep import capture_pattern

    last = ""
    for attempt in range(step.attempts):
        ctx.ask(f"placed_{attempt}", "Mirror placed? (press to check)", "action", True)
        frame = capture_pattern(camera, projector, _black(projector))
        rec = ctx.session.add_frame(step.id, attempt, frame.image, meta=_truth_meta(frame))
        ctx.emit(
            ev.FrameCaptured(
                run_uid=ctx.run_uid,
                step=step.id,
                index=attempt,
                count=step.attempts,
                path=str(ctx.session.frame_path(rec)),
            )
        )
        check = check_mirror_placement(ctx.session.read_frame(rec), cam, radii, options)
        if check.ok:
            ctx.instruct(f"Mirror found: pose angle {check.pose_angle_deg:.1f} degrees")
            points = [] if check.rims is None else check.rims.outer.points.tolist()
            ctx.emit(ev.FeaturesFound(run_uid=ctx.run_uid, step=step.id, index=attempt, points=points))
            return {"pose_angle_deg": check.pose_angle_deg, "radii_mm": list(radii), "attempts": attempt + 1}
        last = check.reason
        ctx.emit(ev.ViewRejected(run_uid=ctx.run_uid, step=step.id, index=attempt, reason=check.reason))
        ctx.warn(f"attempt {attempt + 1}: {check.reason}")
    raise RecipeError(
        f"the mirror placement did not pass its check in {step.attempts} attempts: {last}",
        advice="adjust the mirror and resume the session",
    )


def _black(projector):
    import numpy as np

    w, h = projector.resolution
    return np.zeros((h, w), np.uint8)


def run_projector_scan(ctx: RunContext, step) -> dict[str, Any]:
    """Show black, white and the Gray-code patterns on the display, capturing one frame each."""
    from devices.sweep import capture_pattern

    from ..structured import graycode

    devs = ctx.devices
    camera, projector = getattr(devs, "camera", None), getattr(devs, "projector", None)
    if camera is None or projector is None:
        raise DeviceError("a display scan needs a camera and a display/projector")
    w, h = projector.resolution
    pats = graycode.patterns(w, h)
    session = ctx.session
    done = {r.index for r in session.frames(step.id)}
    if getattr(camera, "deterministic_noise", False):
        camera.frames_grabbed = 1_000_000 + len(done)  # frame noise independent of earlier steps
    for i, img in enumerate(pats):
        if i in done:
            continue
        ctx.check_cancel()
        frame = capture_pattern(camera, projector, img)
        rec = session.add_frame(step.id, i, frame.image, meta=_truth_meta(frame))
        ctx.emit(
            ev.FrameCaptured(
                run_uid=ctx.run_uid, step=step.id, index=i, count=len(pats), path=str(session.frame_path(rec))
            )
        )
        ctx.progress((i + 1) / len(pats), f"pattern {i + 1}/{len(pats)}")
    projector.black()
    return {"frames": len(pats), "display_size": [w, h]}


def run_solve_display_mirror(ctx: RunContext, step) -> dict[str, Any]:
    """Solve the display pose from the stored scan frames (read back from disk)."""
    from ..mirror.annular import solve_display_pose
    from ..mirror.solve import SolveOptions

    session = ctx.session
    recs = sorted(session.frames(step.views_from), key=lambda r: r.index)
    if not recs:
        raise RecipeError(f"step {step.id}: the step {step.views_from!r} stored no frames")
    place = next((s for s in session.data["steps"].values() if "radii_mm" in s), None)
    if place is None:
        raise RecipeError(f"step {step.id}: no place_mirror step recorded the mirror radii")
    scan = session.step_state(step.views_from)
    frames = [session.read_frame(r) for r in recs]
    ctx.progress(0.3, "decoding the Gray codes")
    result = solve_display_pose(
        _camera(ctx),
        frames,
        tuple(place["radii_mm"]),
        tuple(scan["display_size"]),
        step.pitch_mm,
        SolveOptions(max_pose_angle_deg=step.max_pose_angle_deg),
    )
    data = result.to_dict()
    session.write_result("display_pose.json", data)
    ctx.emit(ev.Result(run_uid=ctx.run_uid, step=step.id, data=data))
    return {
        "rms_px": data.get("rms_px"),
        "n_correspondences": data.get("n_correspondences"),
        "pose_angle_deg": data.get("pose_angle_deg"),
    }
