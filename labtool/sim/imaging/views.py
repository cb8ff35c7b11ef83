"""Rendered views with ground truth, from the independent imaging pipeline.

Poses follow the static-calibration spec's protocol (:func:`labtool.sim.protocols.spec_protocol_pose`)
scaled so that the pattern spans a chosen fraction of the image width. Truth positions are the
layout's exact feature points (target frame, mm, ``Z = 0``) projected with the camera model,
lens distortion included (pixel centres at integers; ``x_cam = R X + t``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...models.camera import CameraModel
from ...patterns.layout import Disc, Layout, Polygon
from ..protocols import spec_protocol_pose
from .conditions import CONDITIONS, ImagingConditions
from .scene import DeskScene, build_scene, ink_bbox, occluded
from .warp import render_image


@dataclass
class ImagingFrame:
    """One rendered view and its truth.

    image: (h, w) uint8 / uint16 / float32, per the conditions' output type.
    camera, R, t: the camera and the target's world-to-camera pose ``x_cam = R X + t`` (mm).
    features_px: the layout's features projected (name -> (N, 2) px, distortion included).
    features_mm: the same features in the target frame (name -> (N, 2) mm).
    in_image: every feature point lies at least ``margin_px`` inside the image.
    occluded: name -> (N,) bool, the feature points hidden by the scene's occluder.
    tilt_deg: angle between the target's normal and the optical axis.
    conditions: the conditions' name; irradiance: relative linear irradiance before
        exposure ((h, w) float32) when asked for, else None.
    """

    image: np.ndarray
    camera: CameraModel
    R: np.ndarray
    t: np.ndarray
    features_px: dict[str, np.ndarray]
    features_mm: dict[str, np.ndarray]
    in_image: bool
    occluded: dict[str, np.ndarray] = field(default_factory=dict)
    tilt_deg: float = 0.0
    conditions: str = ""
    irradiance: np.ndarray | None = None


def _conditions(conditions: ImagingConditions | str) -> ImagingConditions:
    if isinstance(conditions, str):
        if conditions not in CONDITIONS:
            raise KeyError(f"unknown imaging conditions {conditions!r}; presets: {', '.join(CONDITIONS)}")
        return CONDITIONS[conditions]
    return conditions


def make_scene(layout: Layout, conditions: ImagingConditions | str, rng: np.random.Generator) -> DeskScene:
    """Build the desk scene of ``conditions`` (from ``conditions.scene_seed`` when set)."""
    c = _conditions(conditions)
    scene_rng = np.random.default_rng(c.scene_seed) if c.scene_seed is not None else rng
    return build_scene(layout, c.printing, c.scene, scene_rng)


def project_features(layout: Layout, camera: CameraModel, R: np.ndarray, t: np.ndarray) -> dict:
    """The layout's features projected to pixels (name -> (N, 2))."""
    out = {}
    for name, xy in layout.features.items():
        xy = np.asarray(xy, float).reshape(-1, 2)
        out[name] = camera.project(np.c_[xy, np.zeros(len(xy))], R, t)
    return out


def outline_points(layout: Layout, n_circle: int = 48) -> np.ndarray:
    """Points (N, 2) mm on the outlines of every ink shape and every feature point."""
    pts = [np.asarray(v, float).reshape(-1, 2) for v in layout.features.values()]
    a = 2 * np.pi * np.arange(n_circle) / n_circle
    for s in layout.shapes:
        if isinstance(s, Polygon):
            pts.append(np.asarray(s.vertices, float))
        elif isinstance(s, Disc):
            pts.append(np.asarray(s.centre) + s.radius * np.c_[np.cos(a), np.sin(a)])
    return np.vstack(pts)


def pose_fits(
    camera: CameraModel, R: np.ndarray, t: np.ndarray, points_mm: np.ndarray, margin_px: float
) -> bool:
    """The printed side faces the camera, every point is in front of it and projects at least
    ``margin_px`` inside the image (and within the lens model's monotonic range)."""
    if float(R[:, 2] @ t) >= 0:
        return False
    Xc = np.c_[points_mm, np.zeros(len(points_mm))] @ R.T + t
    if np.any(Xc[:, 2] <= 1e-6):
        return False
    w, h = camera.image_size
    corners = np.array([[0.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0], [w - 1.0, 0.0]])
    corner = camera.pixels_to_normalised(corners)
    if np.any(np.hypot(Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]) > 1.5 * np.max(np.hypot(*corner.T))):
        return False
    uv = camera.project_camera_points(Xc)
    return bool(np.all((uv >= margin_px) & (uv <= np.array([w - 1.0, h - 1.0]) - margin_px)))


def draw_pose(
    layout: Layout,
    camera: CameraModel,
    rng: np.random.Generator,
    tilt_deg: tuple[float, float] | float = (15.0, 60.0),
    width_fraction: tuple[float, float] = (0.25, 0.6),
    margin_px: float = 10.0,
    look_jitter: float = 0.3,
    max_tries: int = 5000,
) -> tuple[np.ndarray, np.ndarray]:
    """A random pose ``(R, t)`` (mm) by the spec protocol, redrawn until :func:`pose_fits`.

    The protocol's unit length is the pattern's half size ``h`` (of its ink bounding box,
    centred on the box): distances are drawn so that the pattern's width ``2h`` spans
    ``width_fraction`` of the image width when seen face-on; the look-at point is jittered by
    ``look_jitter * h``.
    """
    b = ink_bbox(layout)
    centre = np.array([0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]), 0.0])
    half = 0.5 * max(b[2] - b[0], b[3] - b[1])
    f, w = 0.5 * (camera.fx + camera.fy), camera.image_size[0]
    distance = (2 * f / (width_fraction[1] * w), 2 * f / (width_fraction[0] * w))
    pts = outline_points(layout)
    for _ in range(max_tries):
        R, t_unit = spec_protocol_pose(rng, tilt_deg, distance=distance, target_half_width=look_jitter)
        t = t_unit * half - R @ centre
        if pose_fits(camera, R, t, pts, margin_px):
            return R, t
    raise RuntimeError(f"no pose of the {layout.name} pattern fits the image after {max_tries} tries")


def render_view(
    layout: Layout,
    camera: CameraModel,
    R: np.ndarray,
    t: np.ndarray,
    conditions: ImagingConditions | str,
    rng: np.random.Generator,
    *,
    scene: DeskScene | None = None,
    margin_px: float = 10.0,
    keep_irradiance: bool = False,
) -> ImagingFrame:
    """Render ``layout`` seen by ``camera`` at pose ``(R, t)`` (``x_cam = R X + t``, mm).

    ``scene`` reuses a scene from :func:`make_scene` (same layout and conditions); otherwise one
    is built, drawing from ``rng`` (or ``conditions.scene_seed``) before the sensor noise.
    """
    c = _conditions(conditions)
    R, t = np.asarray(R, float), np.asarray(t, float).ravel()
    if scene is None:
        scene = make_scene(layout, c, rng)
    image, irr = render_image(scene, camera, R, t, c.psf, c.sensor, rng, c.supersampling)
    px = project_features(layout, camera, R, t)
    w, h = camera.image_size
    lim = np.array([w - 1.0, h - 1.0]) - margin_px
    inside = all(bool(np.all((p >= margin_px) & (p <= lim))) for p in px.values())
    feats = {k: np.asarray(v, float).reshape(-1, 2) for k, v in layout.features.items()}
    occ = {k: occluded(scene, v) for k, v in feats.items()}
    tilt = float(np.degrees(np.arccos(np.clip(abs(R[2, 2]), 0.0, 1.0))))
    irr = irr if keep_irradiance else None
    return ImagingFrame(image, camera, R, t, px, feats, inside, occ, tilt, c.name, irr)


def render_views(
    layout: Layout,
    camera: CameraModel,
    n_views: int,
    seed: int,
    conditions: ImagingConditions | str = "linear",
    tilt_deg: tuple[float, float] | float = (15.0, 60.0),
    *,
    width_fraction: tuple[float, float] = (0.25, 0.6),
    margin_px: float = 10.0,
    look_jitter: float = 0.3,
    keep_irradiance: bool = False,
) -> list[ImagingFrame]:
    """``n_views`` random views of ``layout``, deterministic per ``seed``.

    The poses, the scene and the sensor noise draw from separate children of ``seed``, so the
    same seed gives the same poses (and the same desk) under every set of conditions.
    """
    c = _conditions(conditions)
    pose_rng, scene_rng, noise_rng = np.random.default_rng(seed).spawn(3)
    poses = [
        draw_pose(layout, camera, pose_rng, tilt_deg, width_fraction, margin_px, look_jitter)
        for _ in range(n_views)
    ]
    scene = make_scene(layout, c, scene_rng)
    return [
        render_view(layout, camera, R, t, c, noise_rng, scene=scene, margin_px=margin_px,
                    keep_irradiance=keep_irradiance)
        for R, t in poses
    ]
