"""Step runners: one function per step kind, ``run(ctx, step) -> info`` (info is stored in
``session.json`` as the step's outputs). Runners only talk to the operator through
``ctx.instruct/ask/progress/warn`` and to the store through ``ctx.session``."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..errors import DegenerateInputError, DeviceError, RecipeError
from . import events as ev
from .context import RunContext
from .schema import CaptureViewsStep, PrintPatternStep, SaveStep, SolveStep


def run_print_pattern(ctx: RunContext, step: PrintPatternStep) -> dict[str, Any]:
    """Write the pattern into the session folder and confirm the printed scale."""
    from ..patterns.dodecagon import dodecagon_layout
    from ..patterns.writers import write_layout

    layout = dodecagon_layout(step.circumradius_mm, step.paper, extended_edges=step.extended_edges)
    path = write_layout(layout, ctx.session.root / step.output)
    ctx.instruct(
        f"Print {path.name} at 100 % scale (no fit-to-page) on matte paper and fix it flat to a rigid "
        f"board. Measure the 100 mm scale bar."
    )
    scale = 1.0
    if step.confirm_scale:
        measured = ctx.ask(
            "scale_bar_mm",
            "Measured length of the printed 100 mm scale bar (mm)",
            "float",
            100.0,
            minimum=80.0,
            maximum=120.0,
        )
        scale = measured / 100.0
        if abs(scale - 1) > 0.005:
            ctx.warn(f"the printer scaled the pattern by {100 * (scale - 1):+.1f} %; using the measured size")
    return {"file": path.name, "circumradius_mm": step.circumradius_mm * scale, "scale": scale}


def _detect_and_store(ctx: RunContext, step: CaptureViewsStep, rec) -> bool:
    from ..detect.polygon import detect_polygon

    image = ctx.session.read_frame(rec)  # what is on disk is what is processed
    det = detect_polygon(image)
    ctx.session.write_features(
        rec,
        {
            "ok": det.ok,
            "reason": det.reason,
            "vertices": det.vertices,
            "edge_points": det.edge_points,
        },
    )
    if det.ok:
        ctx.emit(
            ev.FeaturesFound(
                run_uid=ctx.run_uid,
                step=step.id,
                index=rec.index,
                points=det.vertices.tolist(),
                n_edge_points=int(sum(map(len, det.edge_points))),
            )
        )
    else:
        ctx.emit(ev.ViewRejected(run_uid=ctx.run_uid, step=step.id, index=rec.index, reason=det.reason))
    return det.ok


def _frame_meta(frame) -> dict[str, Any]:
    meta: dict[str, Any] = {
        k: v for k, v in frame.metadata.items() if k in ("exposure_ms", "gain", "projector_frame")
    }
    truth = frame.metadata.get("truth")
    if truth is not None:  # the simulated lab's ground truth travels with the frame
        R, t = truth.poses.get("target", (None, None))
        meta["truth"] = {"K": truth.camera.K, "dist": truth.camera.dist, "R_cam_target": R, "t_cam_target": t}
    return meta


def run_capture_views(ctx: RunContext, step: CaptureViewsStep) -> dict[str, Any]:
    """Capture ``count`` views (resuming after the ones already in the store), detect in each."""
    devs = ctx.devices
    camera = getattr(devs, "camera", None)
    if camera is None:
        raise DeviceError("the device profile has no camera", advice="choose a profile with a camera")
    session = ctx.session
    session.adopt_orphan_frames(step.id)
    done = {r.index for r in session.frames(step.id)}
    for rec in session.frames(step.id):  # features of adopted frames
        if session.read_features(rec) is None:
            _detect_and_store(ctx, step, rec)
    todo = [i for i in range(step.count) if i not in done]
    t0 = time.monotonic()

    def store(
        index: int, frame, commanded: dict[str, float] | None, reached: dict[str, float] | None
    ) -> None:
        meta = _frame_meta(frame)
        if commanded:
            meta["commanded"] = commanded
        rec = session.add_frame(step.id, index, frame.image, rig=reached or {}, meta=meta)
        ctx.emit(
            ev.FrameCaptured(
                run_uid=ctx.run_uid,
                step=step.id,
                index=index,
                count=step.count,
                path=str(session.frame_path(rec)),
                rig=dict(reached or {}),
            )
        )
        ok = _detect_and_store(ctx, step, rec)
        accepted = not ok or step.accept != "prompt" or ctx.ask(
            f"accept_{index}", f"Accept view {index + 1}?", "bool", True
        )
        if not accepted:
            reason = "rejected by the operator"
            session.write_features(rec, {"ok": False, "reason": reason, "vertices": [], "edge_points": []})
            ctx.emit(ev.ViewRejected(run_uid=ctx.run_uid, step=step.id, index=index, reason=reason))
        n_done = len(session.frames(step.id))
        frac = n_done / step.count
        ctx.progress(frac, f"view {n_done}/{step.count}")

    if todo and step.mode == "rig_sweep":
        from devices.sweep import rig_sweep, sweep_positions

        rig = getattr(devs, "rig", None)
        if rig is None:
            raise DeviceError(
                "the capture step sweeps the rig, but the device profile has no rig",
                advice='use a profile with a rig, or set mode = "manual" in the recipe',
            )
        positions = sweep_positions(rig, step.count, tilt_deg=tuple(step.tilt_deg))
        _align_sim_noise(camera, todo[0])

        def on_frame(i: int, n: int, sf) -> None:
            store(todo[i], sf.frame, sf.commanded, sf.reached)

        ctx.progress(len(done) / step.count, f"sweeping the rig over {len(todo)} positions")
        rig_sweep(
            rig,
            camera,
            [positions[i] for i in todo],
            settle_s=step.settle_s,
            progress=on_frame,
            cancel=ctx.cancel,
        )
    elif todo:
        _align_sim_noise(camera, todo[0])
        for index in todo:
            ctx.instruct(
                f"Move the pattern to a new pose (view {index + 1} of {step.count}): whole dodecagon "
                "visible, tilted 20-60 degrees, towards a part of the image not yet covered."
            )
            ctx.ask(f"capture_{index}", f"Capture view {index + 1}", "action", True)
            store(index, camera.grab(), None, None)
    usable = sum(1 for r in session.frames(step.id) if (session.read_features(r) or {}).get("ok"))
    elapsed = time.monotonic() - t0
    if usable < step.min_usable:
        raise DegenerateInputError(
            f"only {usable} of {step.count} views show the whole pattern, the recipe needs {step.min_usable}",
            advice="adjust the pattern or the rig so the whole dodecagon stays in view, then resume",
        )
    return {"frames": step.count, "usable": usable, "elapsed_s": round(elapsed, 3)}


def _align_sim_noise(camera, next_index: int) -> None:
    """The sim camera seeds each frame's noise by its grab count; on resume, start the count at
    the next view so the frames equal those of an uninterrupted run. No effect on real cameras."""
    if getattr(camera, "deterministic_noise", False):
        camera.frames_grabbed = next_index


def run_solve(ctx: RunContext, step: SolveStep) -> dict[str, Any]:
    """Calibrate from the views stored by ``step.views_from`` (read back from disk)."""
    from ..calib.dodecagon import calibrate_dodecagon_images
    from ..calib.refine import RefineOptions

    session = ctx.session
    recs = session.frames(step.views_from)
    if not recs:
        raise RecipeError(f"step {step.id}: the step {step.views_from!r} stored no frames")
    images = [session.read_frame(r) for r in recs]
    radius = (
        session.step_state("print").get("circumradius_mm", 80.0) if "print" in session.data["steps"] else 80.0
    )

    def progress(msg: str, frac: float) -> None:
        ctx.progress(frac, msg)

    result = calibrate_dodecagon_images(
        images,
        [r.file for r in recs],
        circumradius_mm=float(radius),
        options=RefineOptions(fix_skew=step.fix_skew, k3=step.k3),
        refine=step.refine,
        progress=progress,
    )
    data = result.to_dict()
    session.write_result("calibration.json", data)
    session.write_result(
        "residuals.json",
        {
            "views": [
                None
                if r is None
                else {"file": rec.file, "vertex_residuals": r[0], "edge_points": r[1], "edge_residuals": r[2]}
                for r, rec in zip(result.residuals, recs, strict=True)
            ]
        },
    )
    ctx.emit(ev.Result(run_uid=ctx.run_uid, step=step.id, data=data))
    used = sum(v.used for v in result.views)
    return {"rms_px": result.rms_px, "used_views": used, "K": np.asarray(result.camera.K).tolist()}


def opencv_yaml(data: dict[str, Any]) -> str:
    """A camera model in OpenCV's FileStorage YAML (readable by ``cv2.FileStorage``)."""

    def mat(name: str, m: np.ndarray) -> str:
        m = np.atleast_2d(np.asarray(m, float))
        vals = ", ".join(repr(float(v)) for v in m.ravel())
        head = f"{name}: !!opencv-matrix\n   rows: {m.shape[0]}\n   cols: {m.shape[1]}\n"
        return head + f"   dt: d\n   data: [ {vals} ]\n"

    w, h = data["image_size"]
    return (
        "%YAML:1.0\n---\n"
        f"image_width: {w}\nimage_height: {h}\n"
        + mat("camera_matrix", data["K"])
        + mat("distortion_coefficients", np.asarray(data["dist"]).reshape(1, -1))
        + f"avg_reprojection_error: {float(data.get('rms_px', float('nan')))!r}\n"
    )


def run_save(ctx: RunContext, step: SaveStep) -> dict[str, Any]:
    """Export the camera model of the solve as JSON and/or OpenCV YAML."""
    from .. import __version__

    cal = ctx.session.read_result("calibration.json")
    model = {k: cal[k] for k in ("image_size", "K", "dist", "rms_px", "std")}
    model["generated_by"] = {
        "labtool": __version__,
        "session": ctx.session.root.name,
        "recipe": ctx.session.data["recipe"]["name"],
        "seed": ctx.session.seed,
    }
    files = []
    if "json" in step.formats:
        files.append(ctx.session.write_result(f"{step.name}.json", model).name)
    if "opencv-yaml" in step.formats:
        files.append(ctx.session.write_result(f"{step.name}.yaml", opencv_yaml(model)).name)
    ctx.instruct(f"Saved {', '.join(files)} in {ctx.session.root / 'results'}")
    return {"files": files}


RUNNERS = {
    "print_pattern": run_print_pattern,
    "capture_views": run_capture_views,
    "solve": run_solve,
    "save": run_save,
}
