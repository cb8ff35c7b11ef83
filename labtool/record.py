"""The Rerun view of a session: write ``SESSION/recording.rrd`` from the store, read it back.

This is the only labtool module that imports rerun (``rerun-sdk``, pinned at 0.41). The recording
is a *view*: everything in it is regenerated from the session store (``session.json``, ``frames/``,
``features/``, ``results/``) by :func:`write_recording`, so it can be deleted and rebuilt at any
time (``labtool record SESSION``). The logging functions take an explicit
:class:`rerun.RecordingStream`; no global stream is used.

Entity tree (the pattern is the world; lengths in mm, image coordinates in px)::

    world                                   pattern frame: X, Y in the pattern plane, Z out of the
                                            printed side (towards the cameras); static
    world/pattern/outline                   the dodecagon as a closed 3D line strip (z = 0), static
    world/pattern/vertices                  its 12 vertices, labelled 0..11, static
    world/views/<frame stem>                one per view with a solved pose: camera-from-pattern
                                            transform + Pinhole (solved K, image size), static;
                                            views dropped by the solve are drawn red
    world/cam                               the camera of the current frame (timeline ``frame``)
    world/cam/image                         the frame, PNG bytes from disk (EncodedImage)
    world/cam/image/features/vertices       detected vertices (Points2D, labelled 0..11)
    world/cam/image/features/edge_points    detected edge points (Points2D, class id = side)
    world/cam/image/residuals_x100/vertices observed -> model vertex residuals, scaled x100
    world/cam/image/residuals_x100/edges    observed -> model edge residuals (along the side's
                                            normal), scaled x100
    results/camera                          K, distortion, std, RMS, view audit (markdown), static
    results/intrinsics/<name>               fx, fy, cx, cy, skew (px), k1, k2, p1, p2, k3, rms_px:
                                            static scalars
    results/rms/per_iteration               RMS (px) per refinement iteration (timeline ``iteration``)
    results/rms/per_view                    RMS (px) of each used view (timeline ``frame``)
    session/info                            recipe, profile, seed, versions, command (markdown), static
    log                                     step states, view rejections and warnings (TextLog)

Timelines: ``frame`` (sequence: the frame's position in ``session.json``), ``time`` (capture or
event time, Unix s) and ``iteration`` (refinement iteration).

Conventions converted here, at the logging edge:

- labtool pixel centres are at integer coordinates (OpenCV); rerun puts the centre of the top-left
  pixel at (0.5, 0.5). Every logged 2D position, and the principal point of every logged Pinhole,
  is shifted by +0.5 px so features sit on the right pixels. ``results/camera`` and
  ``results/intrinsics`` keep labtool's (OpenCV) values.
- A pose ``x_cam = R @ X_pattern + t`` (pattern-to-camera, mm) is logged as a Transform3D with
  ``relation=ChildFromParent``: the camera entity is the child, the pattern (world) the parent.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import textwrap
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .geometry.rotations import R_from_rvec
from .session import Session

RECORDING_FILE = "recording.rrd"
APPLICATION_ID = "labtool"
RESIDUAL_SCALE = 100.0
"""Residual vectors are drawn this many times longer than they are (entity ``residuals_x100``)."""
RERUN_PIXEL_OFFSET = 0.5
"""Added to labtool (OpenCV) pixel coordinates to get rerun's (pixel centres at +0.5)."""
DEFAULT_CIRCUMRADIUS_MM = 80.0

_VERTEX_COLOR = (230, 60, 60)
_EDGE_COLOR = (60, 200, 90)
_VERTEX_RES_COLOR = (255, 170, 0)
_EDGE_RES_COLOR = (255, 0, 200)
_USED_VIEW_COLOR = (80, 160, 255)
_DROPPED_VIEW_COLOR = (230, 40, 40)
_PATTERN_COLOR = (240, 240, 240)


# ---------------------------------------------------------------------------------------------
# Reading the store


def _read_json(path: Path) -> Any | None:
    """``json.loads`` of a file, or None if it does not exist."""
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def _circumradius_mm(session: Session) -> float:
    """The printed pattern's circumradius (mm), from the step that recorded one (default 80)."""
    for step in session.data.get("steps", {}).values():
        if isinstance(step, dict) and "circumradius_mm" in step:
            return float(step["circumradius_mm"])
    return DEFAULT_CIRCUMRADIUS_MM


def _to_rerun_px(points: np.ndarray) -> np.ndarray:
    """labtool pixel coordinates (N, 2) -> rerun's (centre of the top-left pixel at (0.5, 0.5))."""
    return np.asarray(points, float).reshape(-1, 2) + RERUN_PIXEL_OFFSET


def rerun_pinhole_matrix(K: np.ndarray) -> np.ndarray:
    """The ``image_from_camera`` (3, 3) logged for a labtool K: the principal point + 0.5 px."""
    M = np.array(K, float).reshape(3, 3)
    M[0, 2] += RERUN_PIXEL_OFFSET
    M[1, 2] += RERUN_PIXEL_OFFSET
    return M


def _frame_for_time(frame_times: Sequence[float], t: float) -> int:
    """The ``frame`` sequence value of an event at Unix time ``t``: the last frame captured at or
    before it (0 if none), so log entries show up next to the frames they concern."""
    idx = [i for i, ft in enumerate(frame_times) if ft <= t]
    return idx[-1] if idx else 0


# ---------------------------------------------------------------------------------------------
# Logging functions (each takes the stream explicitly)


def log_setup(rec: rr.RecordingStream, session: Session, *, command: str) -> None:
    """Static setup: world axes, recording name and properties, and the ``session/info`` document.

    ``command`` is the command line that generated this recording (stored with the labtool version
    and the session's seed, per the provenance rule).
    """
    from . import __version__

    data = session.data
    rec.send_recording_name(session.root.name)
    rec.send_property(
        "labtool",
        rr.AnyValues(
            labtool_version=__version__,
            session=session.root.name,
            recipe=str(data.get("recipe", {}).get("name", "")),
            profile=str(data.get("profile", "")),
            seed=int(data.get("seed", 0)),
            run_command=str(data.get("command", "") or "(not recorded)"),
            generated_by=command,
        ),
    )
    # The pattern frame: Z points out of the printed side, towards the cameras.
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    created = data.get("created")
    lines = [
        f"# Session `{session.root.name}`",
        "",
        "| | |",
        "|---|---|",
        f"| recipe | {data.get('recipe', {}).get('name', '?')} |",
        f"| device profile | {data.get('profile', '?')} |",
        f"| seed | {data.get('seed', '?')} |",
        f"| status | {data.get('status', '?')} {data.get('reason', '') or ''} |",
        f"| created | {_iso(created) if created else '?'} |",
        f"| run command | `{data.get('command', '') or '(not recorded)'}` |",
        f"| recording generated by | `{command}` (labtool {__version__}, {_iso(time.time())}) |",
        "",
        "## Package versions",
        "",
        "| package | version |",
        "|---|---|",
    ]
    lines += [f"| {k} | {v} |" for k, v in data.get("versions", {}).items()]
    lines += ["", "## Steps", "", "| step | state |", "|---|---|"]
    lines += [f"| {k} | {v.get('state', '?')} |" for k, v in data.get("steps", {}).items()]
    rec.log("session/info", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)


def _iso(t: float) -> str:
    """Unix time (s) as local ISO date and time."""
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(float(t)))


def log_pattern(rec: rr.RecordingStream, circumradius_mm: float, n_sides: int = 12) -> None:
    """The regular polygon of ``circumradius_mm`` in the pattern plane (z = 0, mm), static.

    Vertex ``k`` is at the angle used by :func:`labtool.patterns.dodecagon.regular_polygon_vertices`
    (the calibration target), so the labels match the detected vertices.
    """
    from .patterns.dodecagon import regular_polygon_vertices

    V = regular_polygon_vertices(circumradius_mm, n_sides)
    V3 = np.c_[V, np.zeros(len(V))]
    rec.log(
        "world/pattern/outline",
        rr.LineStrips3D([np.vstack([V3, V3[:1]])], colors=[_PATTERN_COLOR], radii=0.5),
        static=True,
    )
    rec.log(
        "world/pattern/vertices",
        rr.Points3D(V3, labels=[str(k) for k in range(n_sides)], colors=[_VERTEX_COLOR], radii=1.5),
        static=True,
    )


def log_view_pose(
    rec: rr.RecordingStream,
    entity: str,
    R: np.ndarray,
    t_mm: np.ndarray,
    K: np.ndarray,
    image_size: tuple[int, int],
    *,
    frustum_mm: float,
    color: tuple[int, int, int] | None = None,
    static: bool = False,
) -> None:
    """A camera pose as a pinhole frustum in the pattern's frame.

    ``R`` (3, 3) and ``t_mm`` (3,) map pattern points into the camera, ``x_cam = R @ X + t``.
    ``K`` (3, 3) px in labtool's pixel convention, ``image_size`` ``(width, height)`` px,
    ``frustum_mm`` the depth at which the image plane is drawn.
    """
    # x_cam = R X_pattern + t maps the parent (pattern/world) into the child (camera): ChildFromParent.
    rec.log(
        entity,
        rr.Transform3D(
            mat3x3=np.asarray(R, float),
            translation=np.asarray(t_mm, float),
            relation=rr.TransformRelation.ChildFromParent,
        ),
        static=static,
    )
    rec.log(
        entity,
        rr.Pinhole(
            image_from_camera=rerun_pinhole_matrix(K),
            resolution=[int(image_size[0]), int(image_size[1])],
            camera_xyz=rr.ViewCoordinates.RDF,  # labtool's camera frame: x right, y down, z forward
            image_plane_distance=float(frustum_mm),
            color=color,
        ),
        static=static,
    )


def _side_normals(vertices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Unit normals (M, 2) of the polygon side nearest each point, oriented as in the refinement
    (``n = (-t_y, t_x)`` for the side from vertex k to k+1), so ``-residual * n`` points from the
    observed edge point to the model side."""
    V = np.asarray(vertices, float)
    A, B = V, np.roll(V, -1, axis=0)
    T = B - A
    L2 = np.maximum(np.einsum("ij,ij->i", T, T), 1e-12)
    P = np.asarray(points, float)
    s = np.clip(((P[:, None, :] - A[None]) * T[None]).sum(-1) / L2[None], 0.0, 1.0)
    foot = A[None] + s[..., None] * T[None]
    k = np.argmin(np.linalg.norm(P[:, None, :] - foot, axis=-1), axis=1)
    Tn = T / np.sqrt(L2)[:, None]
    return np.c_[-Tn[k, 1], Tn[k, 0]]


def log_frame_overlays(
    rec: rr.RecordingStream, features: dict[str, Any] | None, residual: dict[str, Any] | None
) -> None:
    """Features and scaled residuals of the current frame under ``world/cam/image``.

    Every overlay entity is logged on every frame (empty when absent), so a frame without features
    never shows the previous frame's. ``features``: ``{ok, vertices (12, 2) px, edge_points: 12 lists
    of (M_k, 2) px}``; ``residual``: ``{vertex_residuals (12, 2) px (model - observed), edge_points
    (M, 2) px, edge_residuals (M,) px (signed distance along the side normal)}``.
    """
    base = "world/cam/image"
    empty = np.zeros((0, 2))
    ok = bool(features and features.get("ok"))
    V = np.asarray(features["vertices"], float).reshape(-1, 2) if ok else empty
    E_sides = [np.asarray(p, float).reshape(-1, 2) for p in features["edge_points"]] if ok else []
    E = np.vstack(E_sides) if E_sides else empty
    side = np.concatenate([np.full(len(p), k) for k, p in enumerate(E_sides)]) if E_sides else np.zeros(0)
    rec.log(
        f"{base}/features/vertices",
        rr.Points2D(
            _to_rerun_px(V), labels=[str(k) for k in range(len(V))], colors=[_VERTEX_COLOR], radii=3.0
        ),
    )
    rec.log(
        f"{base}/features/edge_points",
        rr.Points2D(_to_rerun_px(E), class_ids=side.astype(np.uint16), colors=[_EDGE_COLOR], radii=1.0),
    )

    vo, vv, eo, evec = empty, empty, empty, empty
    if residual is not None and ok:
        vr = np.asarray(residual["vertex_residuals"], float).reshape(-1, 2)
        if len(vr) == len(V):
            vo, vv = V, vr * RESIDUAL_SCALE
        ep = np.asarray(residual["edge_points"], float).reshape(-1, 2)
        er = np.asarray(residual["edge_residuals"], float).reshape(-1)
        if len(ep) and len(ep) == len(er) and len(V) >= 3:
            eo, evec = ep, -er[:, None] * _side_normals(V, ep) * RESIDUAL_SCALE
    rec.log(
        f"{base}/residuals_x100/vertices",
        rr.Arrows2D(origins=_to_rerun_px(vo), vectors=vv, colors=[_VERTEX_RES_COLOR], radii=1.0),
    )
    rec.log(
        f"{base}/residuals_x100/edges",
        rr.Arrows2D(origins=_to_rerun_px(eo), vectors=evec, colors=[_EDGE_RES_COLOR], radii=0.5),
    )


def _fmt(v: float | None, spec: str) -> str:
    return "" if v is None else format(float(v), spec)


def camera_markdown(cal: dict[str, Any], truth: dict[str, Any] | None = None) -> str:
    """The solved camera (``results/calibration.json``) as a markdown document: K and distortion
    with standard deviations (and the simulator's ground truth if known), RMS and the view audit."""
    K = np.asarray(cal["K"], float)
    d = np.r_[np.asarray(cal.get("dist", []), float).ravel(), np.zeros(5)][:5]
    std = cal.get("std", {}) or {}
    views = cal.get("views", []) or []
    w, h = cal.get("image_size", ["?", "?"])
    tK = np.asarray(truth["K"], float) if truth and "K" in truth else None
    td = np.r_[np.asarray(truth.get("dist", []), float).ravel(), np.zeros(5)][:5] if tK is not None else None
    rows = [
        ("fx (px)", K[0, 0], "fx", None if tK is None else tK[0, 0]),
        ("fy (px)", K[1, 1], "fy", None if tK is None else tK[1, 1]),
        ("cx (px)", K[0, 2], "cx", None if tK is None else tK[0, 2]),
        ("cy (px)", K[1, 2], "cy", None if tK is None else tK[1, 2]),
        ("skew (px)", K[0, 1], "skew", None if tK is None else tK[0, 1]),
    ]
    for i, n in enumerate(("k1", "k2", "p1", "p2", "k3")):
        rows.append((n, d[i], n, None if td is None else td[i]))
    used = sum(1 for v in views if v.get("used"))
    rms = cal.get("rms_px")
    out = [
        f"# Camera ({cal.get('method', '?')}, {w} x {h} px)",
        "",
        f"RMS residual **{_fmt(rms, '.4f')} px**, {used} of {len(views)} views used, "
        f"{len(cal.get('rms_history', []) or [])} refinement iterations.",
        "",
        "| parameter | value | std | " + ("truth (sim) |" if tK is not None else ""),
        "|---|---:|---:|" + ("---:|" if tK is not None else ""),
    ]
    for label, val, key, tv in rows:
        s = std.get(key)
        spec = ".3f" if "px" in label else ".6g"
        cells = [label, _fmt(val, spec), "fixed" if s is None else f"{float(s):.2g}"]
        if tK is not None:
            cells.append(_fmt(tv, spec))
        out.append("| " + " | ".join(cells) + " |")
    out += ["", "K (px, pixel centres at integers) =", "", "```"]
    out += ["  ".join(f"{x:12.4f}" for x in row) for row in K]
    out += ["```", "", "## Views", ""]
    out += ["| view | used | tilt (deg) | RMS (px) | reason |", "|---|---|---:|---:|---|"]
    for v in views:
        used_s = "yes" if v.get("used") else "no"
        out.append(
            f"| {v.get('file', '?')} | {used_s} | {_fmt(v.get('tilt_deg'), '.1f')} "
            f"| {_fmt(v.get('rms_px'), '.4f')} | {v.get('reason', '')} |"
        )
    return "\n".join(out)


def log_results(rec: rr.RecordingStream, cal: dict[str, Any], truth: dict[str, Any] | None = None) -> None:
    """The solved camera: ``results/camera`` (markdown), static ``results/intrinsics/*`` scalars and
    the RMS per refinement iteration on the ``iteration`` timeline."""
    rec.log(
        "results/camera",
        rr.TextDocument(camera_markdown(cal, truth), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )
    K = np.asarray(cal["K"], float)
    d = np.r_[np.asarray(cal.get("dist", []), float).ravel(), np.zeros(5)][:5]
    values = {
        "fx": K[0, 0],
        "fy": K[1, 1],
        "cx": K[0, 2],
        "cy": K[1, 2],
        "skew": K[0, 1],
        "k1": d[0],
        "k2": d[1],
        "p1": d[2],
        "p2": d[3],
        "k3": d[4],
    }
    if cal.get("rms_px") is not None:
        values["rms_px"] = float(cal["rms_px"])
    for name, v in values.items():
        rec.log(f"results/intrinsics/{name}", rr.Scalars(float(v)), static=True)
    rec.log(
        "results/rms/per_iteration", rr.SeriesLines(names="RMS per iteration (px)", widths=2.0), static=True
    )
    rec.reset_time()
    for i, r in enumerate(cal.get("rms_history", []) or []):
        rec.set_time("iteration", sequence=i)
        rec.log("results/rms/per_iteration", rr.Scalars(float(r)))
    rec.reset_time()


def log_text_events(rec: rr.RecordingStream, session: Session, frame_times: Sequence[float]) -> None:
    """Step states, the session status and warnings as TextLog at ``log``, on the ``time`` timeline
    (their Unix time) and on ``frame`` (the last frame captured before them)."""
    data = session.data
    events: list[tuple[float, str, str]] = []
    levels = {
        "done": rr.TextLogLevel.INFO,
        "running": rr.TextLogLevel.DEBUG,
        "failed": rr.TextLogLevel.ERROR,
        "cancelled": rr.TextLogLevel.WARN,
    }
    for step_id, info in data.get("steps", {}).items():
        state = str(info.get("state", "?"))
        t = info.get(f"{state}_at") or info.get("running_at") or data.get("created") or 0.0
        extra = {k: v for k, v in info.items() if k != "state" and not k.endswith("_at") and k != "K"}
        detail = ", ".join(f"{k}={v}" for k, v in extra.items())
        events.append(
            (
                float(t),
                levels.get(state, rr.TextLogLevel.INFO),
                f"step {step_id}: {state}" + (f" ({detail})" if detail else ""),
            )
        )
    for w in data.get("warnings", []) or []:
        events.append((float(w.get("time", 0.0)), rr.TextLogLevel.WARN, f"warning: {w.get('message', '')}"))
    status = data.get("status")
    if status:
        level = rr.TextLogLevel.INFO if status == "done" else rr.TextLogLevel.WARN
        reason = data.get("reason") or ""
        events.append(
            (float(data.get("updated", 0.0)), level, f"session {status}" + (f": {reason}" if reason else ""))
        )
    rec.reset_time()
    for t, level, text in sorted(events, key=lambda e: e[0]):
        rec.set_time("frame", sequence=_frame_for_time(frame_times, t))
        rec.set_time("time", timestamp=t)
        rec.log("log", rr.TextLog(text, level=level))
    rec.reset_time()


def build_blueprint() -> rrb.Blueprint:
    """The saved layout: 3D poses (pattern frame) and the current frame with features and residuals
    side by side; the RMS time series and the text documents and log below."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="world", name="Poses in the pattern frame (mm)"),
                rrb.Spatial2DView(origin="world/cam/image", name="Frame: features, residuals x100 (px)"),
                column_shares=[1, 1],
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(
                    origin="results/rms", name="RMS px (per view on 'frame', per iteration on 'iteration')"
                ),
                rrb.Tabs(
                    rrb.TextDocumentView(origin="results/camera", name="Camera"),
                    rrb.TextDocumentView(origin="session/info", name="Session"),
                    rrb.TextLogView(origin="log", name="Log"),
                ),
                column_shares=[1, 1],
            ),
            row_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="frame"),
        collapse_panels=False,
    )


def log_session(rec: rr.RecordingStream, session: Session, *, command: str) -> None:
    """Log a whole session store into ``rec`` (frames, features, poses, results, logs)."""
    root = session.root
    log_setup(rec, session, command=command)
    radius = _circumradius_mm(session)
    log_pattern(rec, radius)

    cal = _read_json(root / "results" / "calibration.json")
    res = _read_json(root / "results" / "residuals.json")
    by_file: dict[str, dict[str, Any]] = {}
    if cal:
        poses = cal.get("poses", []) or []
        res_views = (res or {}).get("views", []) or []
        for i, v in enumerate(cal.get("views", []) or []):
            by_file[str(v.get("file"))] = {
                "view": v,
                "pose": poses[i] if i < len(poses) else None,
                "residual": res_views[i] if i < len(res_views) else None,
            }

    records = session.frames()
    truth = next((r.meta["truth"] for r in records if isinstance(r.meta.get("truth"), dict)), None)
    K = np.asarray(cal["K"], float) if cal else None
    image_size = tuple(cal["image_size"]) if cal else None
    frustum_mm = radius

    if cal:
        log_results(rec, cal, truth)
        rec.log(
            "results/rms/per_view", rr.SeriesPoints(names="RMS per view (px)", marker_sizes=4.0), static=True
        )
        for file, item in by_file.items():
            if item["pose"] is None:
                continue
            R = R_from_rvec(np.asarray(item["pose"]["rvec"], float))
            log_view_pose(
                rec,
                f"world/views/{Path(file).stem}",
                R,
                np.asarray(item["pose"]["t_mm"], float),
                K,
                image_size,
                frustum_mm=frustum_mm,
                color=_USED_VIEW_COLOR if item["view"].get("used") else _DROPPED_VIEW_COLOR,
                static=True,
            )

    frame_times = [r.time for r in records]
    for i, r in enumerate(records):
        rec.set_time("frame", sequence=i)
        rec.set_time("time", timestamp=r.time)
        item = by_file.get(r.file, {})
        pose = item.get("pose")
        if pose is not None and K is not None:
            R = R_from_rvec(np.asarray(pose["rvec"], float))
            log_view_pose(
                rec, "world/cam", R, np.asarray(pose["t_mm"], float), K, image_size, frustum_mm=frustum_mm
            )
        else:
            rec.log("world/cam", rr.Clear(recursive=False))  # no pose for this frame: no stale frustum
        png = session.frame_path(r)
        if png.is_file():
            # the PNG bytes as stored: no decoding, and the .rrd stays as small as the frames
            rec.log(
                "world/cam/image", rr.EncodedImage(contents=png.read_bytes(), media_type=_media_type(png))
            )
        else:
            rec.log("world/cam/image", rr.Clear(recursive=False))
            rec.log("log", rr.TextLog(f"{r.file}: frame file missing", level=rr.TextLogLevel.ERROR))
        feats = session.read_features(r)
        view = item.get("view") or {}
        log_frame_overlays(rec, feats, item.get("residual") if view.get("used", True) else None)
        if feats is not None and not feats.get("ok"):
            rec.log(
                "log",
                rr.TextLog(f"{r.file}: no features ({feats.get('reason', '')})", level=rr.TextLogLevel.WARN),
            )
        if view and not view.get("used") and view.get("reason"):
            rec.log(
                "log",
                rr.TextLog(f"{r.file}: not used by the solve ({view['reason']})", level=rr.TextLogLevel.WARN),
            )
        if view.get("used") and view.get("rms_px") is not None:
            rec.log("results/rms/per_view", rr.Scalars(float(view["rms_px"])))
    rec.reset_time()
    log_text_events(rec, session, frame_times)


def _media_type(path: Path) -> str:
    """The media type of an image file, from its suffix (frames are PNG)."""
    return {".jpg": "image/jpeg", ".jpeg": "image/jpeg"}.get(path.suffix.lower(), "image/png")


def write_recording(session_root: Path, out: Path | None = None, *, command: str | None = None) -> Path:
    """(Re)generate the session's Rerun recording from the store alone; returns its path.

    ``out`` defaults to ``SESSION/recording.rrd``. The file is written under a temporary name and
    moved into place, so a failed run never leaves a truncated recording. ``command`` is the command
    line stored as provenance (default: this process's ``sys.argv``). Raises
    :class:`labtool.errors.SessionError` if ``session_root`` is not a session.
    """
    session = Session.open(session_root)
    out = Path(out) if out is not None else session.root / RECORDING_FILE
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    os.close(fd)
    os.chmod(tmp, 0o644)  # mkstemp makes it private; the recording is meant to be shared
    try:
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=session.root.name)
        rec.set_log_time_enabled(False)  # the regeneration time is no timeline of the session
        rec.save(tmp, default_blueprint=build_blueprint())
        try:
            log_session(rec, session, command=command if command is not None else " ".join(sys.argv))
            rec.flush()
        finally:
            rec.disconnect()
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out


# ---------------------------------------------------------------------------------------------
# Reading back


def _column(rb: Any, name: str) -> list[Any] | None:
    """A record batch column as a Python list, or None if absent."""
    return rb.column(name).to_pylist() if name in rb.schema.names else None


def summarize_recording(path: Path) -> dict[str, Any]:
    """Read a labtool ``.rrd`` back with :class:`rerun.chunk.RrdReader` and summarise it.

    Returns a JSON-ready dict: ``path``, ``size_bytes``, ``recording_id``, ``properties`` (labtool
    version, session, seed, ...), ``entities`` (sorted paths), ``timelines``, ``n_frames`` and
    ``frame_range`` (values of the ``frame`` timeline carrying an image), ``n_frames_with_features``,
    ``n_poses`` (entities under ``world/views``), ``has_results``, ``intrinsics`` (name -> value,
    labtool pixel convention), ``rms_history`` (px per iteration), ``n_log_entries``, ``n_warnings``
    and ``has_blueprint``.
    """
    from rerun.chunk import RrdReader

    path = Path(path)
    reader = RrdReader(str(path))
    stores = reader.recordings()
    summary: dict[str, Any] = {
        "path": str(path),
        "size_bytes": path.stat().st_size,
        "recording_id": stores[0].recording_id if stores else None,
        "properties": {},
        "entities": [],
        "timelines": [],
        "n_frames": 0,
        "frame_range": None,
        "n_frames_with_features": 0,
        "n_poses": 0,
        "has_results": False,
        "intrinsics": {},
        "rms_history": [],
        "n_log_entries": 0,
        "n_warnings": 0,
        "has_blueprint": bool(reader.blueprints()),
    }
    if not stores:
        return summary
    entities: set[str] = set()
    timelines: set[str] = set()
    image_frames: set[int] = set()
    feature_frames: set[int] = set()
    poses: set[str] = set()
    rms: dict[int, float] = {}
    for chunk in reader.stream(store=stores[0]).to_chunks():
        ent = chunk.entity_path
        rb = chunk.to_record_batch()
        if ent.startswith("/__properties"):
            if ent == "/__properties/labtool":
                for name in rb.schema.names:
                    if not name.startswith("rerun."):
                        vals = rb.column(name).to_pylist()[0]
                        summary["properties"][name] = vals[0] if isinstance(vals, list) and vals else vals
            continue
        entities.add(ent.lstrip("/"))
        timelines.update(chunk.timeline_names)
        frames = _column(rb, "frame")
        if ent == "/world/cam/image" and frames is not None and "EncodedImage:blob" in rb.schema.names:
            blobs = rb.column("EncodedImage:blob").to_pylist()
            image_frames.update(f for f, b in zip(frames, blobs, strict=True) if b)
        elif ent == "/world/cam/image/features/vertices" and frames is not None:
            pos = rb.column("Points2D:positions").to_pylist()
            feature_frames.update(f for f, p in zip(frames, pos, strict=True) if p)
        elif ent.startswith("/world/views/") and "Transform3D:translation" in rb.schema.names:
            poses.add(ent)
        elif ent.startswith("/results/intrinsics/") and "Scalars:scalars" in rb.schema.names:
            value = rb.column("Scalars:scalars").to_pylist()[-1][0]
            summary["intrinsics"][ent.rsplit("/", 1)[1]] = float(value)
        elif ent == "/results/rms/per_iteration" and "Scalars:scalars" in rb.schema.names:
            its = _column(rb, "iteration") or []
            for i, v in zip(its, rb.column("Scalars:scalars").to_pylist(), strict=True):
                rms[int(i)] = float(v[0])
        elif ent == "/log" and "TextLog:text" in rb.schema.names:
            texts = rb.column("TextLog:text").to_pylist()
            summary["n_log_entries"] += len(texts)
            summary["n_warnings"] += sum(1 for t in texts if t and str(t[0]).startswith("warning:"))
    summary["entities"] = sorted(entities)
    summary["timelines"] = sorted(timelines)
    summary["n_frames"] = len(image_frames)
    summary["frame_range"] = [min(image_frames), max(image_frames)] if image_frames else None
    summary["n_frames_with_features"] = len(feature_frames)
    summary["n_poses"] = len(poses)
    summary["has_results"] = "results/camera" in entities and bool(summary["intrinsics"])
    summary["rms_history"] = [rms[i] for i in sorted(rms)]
    return summary


def _size(n: int) -> str:
    """A byte count for people (kB, MB)."""
    return f"{n / 1e6:.1f} MB" if n >= 1e6 else f"{n / 1e3:.0f} kB"


def format_summary(summary: dict[str, Any]) -> str:
    """The :func:`summarize_recording` dict as a few aligned lines for the terminal."""
    s = summary
    p = s.get("properties", {})
    lines = [f"recording  {s['path']} ({_size(s['size_bytes'])})"]
    if p:
        lines.append(
            f"session    {p.get('session', '?')}: recipe {p.get('recipe', '?')}, "
            f"profile {p.get('profile', '?')}, seed {p.get('seed', '?')}, "
            f"labtool {p.get('labtool_version', '?')}"
        )
    fr = s.get("frame_range")
    lines.append(
        f"frames     {s['n_frames']} images on timeline 'frame'"
        + (f" ({fr[0]}..{fr[1]})" if fr else "")
        + f", {s['n_frames_with_features']} with features"
    )
    lines.append(f"poses      {s['n_poses']} camera frustums in the pattern frame (world/views/*)")
    if s.get("has_results"):
        k = s["intrinsics"]
        cam = "  ".join(f"{n} {k[n]:.2f}" for n in ("fx", "fy", "cx", "cy") if n in k)
        dist = "  ".join(f"{n} {k[n]:.4g}" for n in ("k1", "k2", "p1", "p2", "k3") if n in k)
        lines.append(f"camera     {cam} px")
        lines.append(f"distortion {dist}")
        rh = s.get("rms_history") or []
        rms = k.get("rms_px", rh[-1] if rh else float("nan"))
        lines.append(
            f"rms        {rms:.4f} px after {len(rh)} refinement iterations"
            + (f" (first {rh[0]:.4f} px)" if rh else "")
        )
    else:
        lines.append("camera     no calibration results in the recording (solve not run or failed)")
    lines.append(f"log        {s['n_log_entries']} entries, {s['n_warnings']} warnings")
    bp = "yes" if s["has_blueprint"] else "no"
    lines.append(f"timelines  {', '.join(s['timelines'])}; saved blueprint: {bp}")
    shown = [e for e in s["entities"] if not e.startswith(_GROUPED)]
    for prefix in _GROUPED:
        n = sum(1 for e in s["entities"] if e.startswith(prefix))
        if n:
            shown.append(f"{prefix}* ({n})")
    listing = textwrap.wrap(", ".join(sorted(shown)), width=98)
    lines.append(f"entities   {len(s['entities'])}: " + ("\n" + " " * 11).join(listing))
    return "\n".join(lines)


_GROUPED = ("world/views/", "results/intrinsics/")
"""Entity families that :func:`format_summary` lists as one item with a count."""
