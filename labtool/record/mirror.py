"""The annular-mirror display calibration (Fu et al.) in the recording.

The world is the camera's frame here (x right, y down, z forward, mm): nothing moves, so the
scene is static and the frames (the placement check, then black, white and the Gray codes) play
on the ``frame`` timeline under a fixed camera.

Entities::

    world/cam                               the input camera model (Pinhole at the origin), static
    world/display                           the solved display pose, ``X_cam = R X_display + T``
    world/display/area                      the display's active area (closed 3D strip, mm)
    world/mirror/rims                       the mirror's outer and inner rims in the solved plane
    world/cam/image/model/rims              the rims projected into the image (LineStrips2D)
    world/cam/image/model/board_lines       the board's two printed lines found in the image
    results/display_pose                    pose, mirror plane, RMS, correspondences (markdown)
    results/display_pose/<name>             pose_angle_deg, rms_px, mirror_distance_mm,
                                            n_correspondences: static scalars

Results: ``results/display_pose.json`` (:meth:`labtool.mirror.solve.DisplayMirrorResult.to_dict`)
and ``results/input_camera.json`` (the camera model the run loaded).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr

from ..errors import InputError, RecordingError
from ._common import IMAGE, MODEL_COLOR, PATTERN_COLOR, StoreView, closed, log_pinhole, to_rerun_px
from .recorders import PatternRecorder, register
from .results import fmt

N_SAMPLES = 180
CAMERA_FRUSTUM_MM = 60.0
DISPLAY_POSE = "display_pose.json"
INPUT_CAMERA = "input_camera.json"


def _clip_line(line: Any, size: tuple[int, int]) -> np.ndarray | None:
    """The segment (2, 2) px of the homogeneous line ``a u + b v + c = 0`` inside the image."""
    a, b, c = (float(x) for x in line)
    w, h = size
    pts = []
    if abs(b) > 1e-12:
        pts += [(u, -(a * u + c) / b) for u in (0.0, w - 1.0)]
    if abs(a) > 1e-12:
        pts += [(-(b * v + c) / a, v) for v in (0.0, h - 1.0)]
    inside = [p for p in pts if -1e-6 <= p[0] <= w - 1 + 1e-6 and -1e-6 <= p[1] <= h - 1 + 1e-6]
    if len(inside) < 2:
        return None
    P = np.array(inside)
    d = np.linalg.norm(P[:, None] - P[None], axis=-1)
    i, j = np.unravel_index(np.argmax(d), d.shape)
    return P[[i, j]]


def _rim(centre: np.ndarray, normal: np.ndarray, radius: float) -> np.ndarray:
    """A circle (N_SAMPLES, 3) of ``radius`` about ``centre`` in the plane of unit ``normal``."""
    n = normal / np.linalg.norm(normal)
    a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    t = np.linspace(0.0, 2 * np.pi, N_SAMPLES, endpoint=False)
    return centre + radius * (np.cos(t)[:, None] * a + np.sin(t)[:, None] * b)


@register
class MirrorRecorder(PatternRecorder):
    """The display seen through an annular mirror: the camera, the display pose, the mirror."""

    name = "annular-mirror"
    step_kinds = ("place_mirror", "projector_scan")
    solve_methods = ("display-mirror",)
    documents = (("results/display_pose", "Display pose"),)
    world_coordinates = rr.ViewCoordinates.RDF
    world_title = "Camera, mirror and display in the camera frame (mm)"

    def __init__(self, store: StoreView) -> None:
        super().__init__(store)
        self.pose = store.result(DISPLAY_POSE)
        self.camera = None
        cam = store.result(INPUT_CAMERA)
        if cam is not None:
            from ..models.camera import CameraModel

            try:
                self.camera = CameraModel.from_dict(cam)
            except (InputError, ValueError) as exc:
                where = store.session.root / "results" / INPUT_CAMERA
                raise RecordingError(f"{where}: not a camera model ({exc})") from None

    def log_static(self, rec: rr.RecordingStream) -> None:
        cam = self.camera
        if cam is not None:
            log_pinhole(rec, "world/cam", cam.K, cam.image_size, frustum_mm=CAMERA_FRUSTUM_MM, static=True)
        p = self.pose
        if not isinstance(p, dict) or "R" not in p or "T" not in p:
            return
        rec.log(
            "world/display",
            rr.Transform3D(mat3x3=np.asarray(p["R"], float), translation=np.asarray(p["T"], float)),
            static=True,
        )
        w, h = p.get("display_size", [0, 0])
        pitch = float(p.get("pitch_mm", 0.0))
        if w and h and pitch:
            W, H = w * pitch, h * pitch
            area = np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0]], float)
            rec.log(
                "world/display/area",
                rr.LineStrips3D([closed(area)], colors=[PATTERN_COLOR], radii=1.0),
                static=True,
            )
        centre, normal = p.get("mirror_centre"), p.get("mirror_normal")
        radii = p.get("radii_mm") or []
        if centre is None or normal is None or not radii:
            return
        rims = [_rim(np.asarray(centre, float), np.asarray(normal, float), float(r)) for r in radii]
        rec.log(
            "world/mirror/rims", rr.LineStrips3D([closed(r) for r in rims], colors=[MODEL_COLOR], radii=0.5),
            static=True,
        )  # fmt: skip
        if cam is None:
            return
        rec.log(
            f"{IMAGE}/model/rims",
            rr.LineStrips2D(
                [to_rerun_px(closed(cam.project_camera_points(r))) for r in rims if (r[:, 2] > 0).all()],
                colors=[MODEL_COLOR],
                radii=0.5,
            ),
            static=True,
        )
        segs = [
            s for s in (_clip_line(ln, cam.image_size) for ln in p.get("lines_px") or []) if s is not None
        ]
        rec.log(
            f"{IMAGE}/model/board_lines",
            rr.LineStrips2D([to_rerun_px(s) for s in segs], colors=[PATTERN_COLOR], radii=0.5),
            static=True,
        )

    def log_results(self, rec: rr.RecordingStream) -> None:
        p = self.pose
        if not isinstance(p, dict):
            return
        rec.log(
            "results/display_pose",
            rr.TextDocument(display_pose_markdown(p), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
        for name in ("pose_angle_deg", "rms_px", "mirror_distance_mm", "n_correspondences"):
            if p.get(name) is not None:
                rec.log(f"results/display_pose/{name}", rr.Scalars(float(p[name])), static=True)


def display_pose_markdown(p: dict[str, Any]) -> str:
    """The display pose result (``display_pose.json``) as markdown."""
    R = np.asarray(p.get("R", np.eye(3)), float)
    T = np.asarray(p.get("T", np.zeros(3)), float)
    std = p.get("std") or {}
    out = [
        "# Display pose through the annular mirror",
        "",
        f"Reprojection RMS **{fmt(p.get('rms_px'), '.4f')} px** over {p.get('n_correspondences', '?')} "
        f"correspondences ({p.get('n_outliers', 0)} outliers); mirror pose angle "
        f"{fmt(p.get('pose_angle_deg'), '.2f')} deg at {fmt(p.get('mirror_distance_mm'), '.1f')} mm.",
        "",
        "`X_cam = R X_display + T` (mm; the display's origin at its top-left pixel).",
        "",
        "```",
        *("  ".join(f"{x:10.6f}" for x in row) for row in R),
        "```",
        "",
        f"T = ({', '.join(f'{x:.3f}' for x in T)}) mm",
    ]
    if std:

        def num(v: Any) -> str:
            return ", ".join(f"{float(x):.3g}" for x in np.ravel(v)) if v is not None else "?"

        out += ["", "Standard deviations: " + "; ".join(f"{k} {num(v)}" for k, v in std.items())]
    return "\n".join(out)
